"""A study on a real Dask cluster: a LocalCluster of 2 worker processes on 127.0.0.1,
started and closed by the test, reached through its scheduler address as
``formation sweep --scheduler`` reaches one."""

from __future__ import annotations

from pathlib import Path

import pytest
from study_files import study_data, write_study

from formation_cli.main import main
from studies.engine import ResultStore, SerialExecutor, prepare, read_table, run_study
from studies.spec import load_study

distributed = pytest.importorskip("distributed")


@pytest.mark.slow
def test_sweep_on_a_local_dask_cluster_equals_the_serial_run(tmp_path: Path) -> None:
    path = write_study(tmp_path, study_data())
    with distributed.LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        scheduler_port=0,
        dashboard_address=None,
    ) as cluster:
        out = tmp_path / "dask"
        status = main(
            [
                "sweep",
                str(path),
                "--scheduler",
                cluster.scheduler_address,
                "--out",
                str(out),
                "--cache-dir",
                str(tmp_path / "gains"),
            ]
        )
    assert status == 0
    on_dask = read_table(out / "flights.csv")
    prepared = prepare(load_study(path), tmp_path / "gains")
    here = run_study(prepared, ResultStore(tmp_path / "serial", prepared.spec), SerialExecutor())
    assert len(on_dask) == 6
    assert [{**r, "wall_time_s": 0.0} for r in on_dask] == [
        {**r, "wall_time_s": 0.0} for r in here.rows
    ]
