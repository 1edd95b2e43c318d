import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before any test module imports mujoco


import pytest  # noqa: E402


def pytest_collection_modifyitems(config, items):
    """``slow`` (left out by the development tier ``pytest -m "not slow"``): every test that builds
    real robosuite envs (marked ``robosuite``; doctests that make one), plus the ones marked slow."""
    from _pytest.doctest import DoctestItem

    for item in items:
        builds_env = isinstance(item, DoctestItem) and any(
            "make_env(" in example.source or "robosuite.make(" in example.source for example in item.dtest.examples
        )
        if item.get_closest_marker("robosuite") or builds_env:
            item.add_marker(pytest.mark.slow)


@pytest.fixture
def one_torch_thread():
    """The test machine's cores are shared: one torch thread is faster than contention, and bitwise
    deterministic. Modules opt in with ``pytestmark = pytest.mark.usefixtures("one_torch_thread")``."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)
