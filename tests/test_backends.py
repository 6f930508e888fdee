"""The job backends' interface, on the local backend (the Ray one: test_distributed.py)."""

import os
import sys

import pytest

from vunet_gym.backends import LocalBackend, make_backend, require_dir


def _pid_and_square(x: int) -> tuple[int, int]:
    return os.getpid(), x * x


def _fail_on_three(x: int) -> int:
    if x == 3:
        raise RuntimeError("job 3 failed")
    return x


def test_one_local_worker_runs_the_jobs_here_in_order():
    results = list(make_backend("local", 1).map_unordered(_pid_and_square, range(5)))
    assert results == [(os.getpid(), x * x) for x in range(5)]


def test_local_workers_run_every_job_in_other_processes():
    backend = LocalBackend(2, start_method="fork")
    results = list(backend.map_unordered(_pid_and_square, range(6)))
    backend.close()
    assert sorted(r[1] for r in results) == [x * x for x in range(6)]
    assert os.getpid() not in {r[0] for r in results}


def test_a_failing_job_raises_in_the_caller():
    with pytest.raises(RuntimeError, match="job 3 failed"):
        list(LocalBackend(2, start_method="fork").map_unordered(_fail_on_three, range(5)))


def test_bad_backend_settings_are_named():
    with pytest.raises(ValueError, match="backend must be one of"):
        make_backend("dask")
    with pytest.raises(ValueError, match="--ray-address applies to --backend ray only"):
        make_backend("local", 2, address="auto")
    with pytest.raises(ValueError, match="workers must be >= 1"):
        make_backend("local", 0)


def test_ray_backend_without_ray_says_what_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray raises ImportError
    with pytest.raises(ValueError, match=r'pip install -e "\.\[distributed\]"'):
        make_backend("ray", 2)


def test_a_job_on_a_node_without_the_output_folder_fails_loudly(tmp_path):
    require_dir(str(tmp_path))
    with pytest.raises(FileNotFoundError, match="shared path every node can reach"):
        require_dir(str(tmp_path / "elsewhere"))
