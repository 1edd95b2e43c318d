import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before any test module imports mujoco

from pathlib import Path  # noqa: E402

import pytest  # noqa: E402

import camvla_suite  # noqa: E402, F401  (before any test module imports torch: OMP_WAIT_POLICY)

ROOT = Path(__file__).resolve().parents[1]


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


@pytest.fixture(scope="session")
def debug_lift_data(tmp_path_factory) -> Path:
    """A folder with ``debug=smoke``'s Lift demos (``lift.hdf5``) and their train45 views, made once per
    test process by bc.py's own data stage. Script tests pass it to ``run_bc(..., data=...)``, which
    copies it, instead of collecting and rendering again (about 35 s a run);
    ``test_bc_debug_runs_end_to_end_and_resumes`` still collects its own."""
    import sys

    from hydra import compose, initialize_config_dir

    sys.path.insert(0, str(ROOT / "experiments"))
    import bc

    folder = tmp_path_factory.mktemp("debug_data")
    with initialize_config_dir(config_dir=str(ROOT / "experiments" / "conf"), version_base="1.3"):
        cfg = compose("bc", overrides=["debug=smoke", f"data.path={folder / 'lift.hdf5'}"])
    bc.prepare_data(cfg, cfg.env)
    return folder
