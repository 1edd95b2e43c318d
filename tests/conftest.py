import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before any test module imports mujoco


import pytest  # noqa: E402


@pytest.fixture
def one_torch_thread():
    """The test machine's cores are shared: one torch thread is faster than contention, and bitwise
    deterministic. Modules opt in with ``pytestmark = pytest.mark.usefixtures("one_torch_thread")``."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)
