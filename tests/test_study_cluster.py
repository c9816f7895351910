"""Studies on Dask for real: a LocalCluster of 1 and 2 workers, and a cluster of separate
processes (``dask scheduler`` + two ``dask worker`` on 127.0.0.1) reached by address — the
same rows as in-process; a worker killed mid-study loses nothing and duplicates nothing.
Every process a test starts is stopped by that test (by pid, in a finally)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from scenarios.core.scenario_file import case_path
from scenarios.study.dataset import TIMING_COLUMNS, read_dataset
from scenarios.study.execute import execute
from scenarios.study.spec_file import load_study

ROOT = Path(__file__).resolve().parent.parent
STUDY = f"""
name = "cluster_small"
seed = 11
replicates = 20
chunk_size = 12
steps = 250
[base]
file = "{case_path("free_paper_stable").as_posix()}"
[factors]
depth_error = [0.1, 0.4, 0.7, 0.9]
interaction = ["desired", "current", "mean"]
noise_px = 0.1
"""  # 240 free-camera runs in 20 chunks


def spec_file(folder: Path) -> Path:
    p = folder / "study.toml"
    if not p.exists():
        p.write_text(STUDY)
    return p


def rows(out: Path):
    return read_dataset(out).drop_columns(list(TIMING_COLUMNS))


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The study file and its in-process rows (computed once for this module)."""
    folder = tmp_path_factory.mktemp("study")
    path = spec_file(folder)
    execute(load_study(path), folder / "in", workers=0, progress=False)
    return path, rows(folder / "in")


def listening(pids) -> dict[int, list[tuple[str, int]]]:
    """The listening TCP sockets (address, port) of each process ``pids``."""
    import psutil

    out = {}
    for pid in pids:
        conns = psutil.Process(pid).net_connections(kind="inet")
        out[pid] = [c.laddr[:2] for c in conns if c.status == psutil.CONN_LISTEN]
    return out


def test_local_cluster_1_and_2_workers_equal_in_process(tmp_path, reference):
    """… and every process of the study (this one: the scheduler, its dashboard, the nannies;
    the worker processes) listens on 127.0.0.1 only."""
    import psutil

    path, ref = reference
    spec = load_study(path)
    assert ref.num_rows == spec.total_runs == 240
    for n in (1, 2):
        said, sockets = [], {}

        def say(line, said=said, sockets=sockets):  # the cluster is up, no chunk sent yet
            said.append(line)
            kids = psutil.Process().children(recursive=True)
            sockets.update(listening([os.getpid(), *(k.pid for k in kids)]))

        execute(spec, tmp_path / f"w{n}", workers=n, progress=False, say=say)
        assert said and said[0].startswith("Dask dashboard: http://127.0.0.1:")
        assert rows(tmp_path / f"w{n}").equals(ref), n
        workers = [pid for pid in sockets if pid != os.getpid() and sockets[pid]]
        assert len(workers) >= n, sockets  # the worker processes (the nannies run here)
        addresses = {a for socks in sockets.values() for a, _ in socks}
        assert addresses == {"127.0.0.1"}, sockets


class Cluster:
    """A scheduler and two workers, each its own process on 127.0.0.1 (nanny-less workers: a
    killed worker stays dead)."""

    def __init__(self, tmp_path: Path) -> None:
        self.file = tmp_path / "scheduler.json"
        self.procs: list[subprocess.Popen] = []
        self.workers: list[subprocess.Popen] = []
        self.log = open(tmp_path / "cluster.log", "w")
        env = {**os.environ, "DASK_DISTRIBUTED__WORKER__DAEMON": "False"}
        cli = [sys.executable, "-m"]
        self.procs.append(self._start([*cli, "distributed.cli.dask_scheduler", "--host",
                          "127.0.0.1", "--port", "0", "--no-dashboard", "--scheduler-file",
                          str(self.file)], env))  # fmt: skip
        self.address = self._address(30)
        for i in range(2):
            self.procs.append(self._start([*cli, "distributed.cli.dask_worker", "--scheduler-file",
                              str(self.file), "--host", "127.0.0.1", "--nthreads", "1",
                              "--no-nanny", "--no-dashboard", "--name", f"w{i}",
                              "--death-timeout", "30"], env))  # fmt: skip
            self.workers.append(self.procs[-1])
        self._wait_workers(2, 60)

    def _start(self, cmd, env) -> subprocess.Popen:
        return subprocess.Popen(cmd, stdout=self.log, stderr=subprocess.STDOUT, env=env,
                                cwd=ROOT, start_new_session=True)  # fmt: skip

    def _address(self, timeout: float) -> str:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.file.exists():
                try:
                    return json.loads(self.file.read_text())["address"]
                except (ValueError, KeyError):
                    pass
            time.sleep(0.05)
        raise TimeoutError("the scheduler did not write its address")

    def _wait_workers(self, n: int, timeout: float) -> None:
        from distributed import Client

        with Client(self.address, timeout="20s") as c:
            c.wait_for_workers(n, timeout=timeout)
            # the workers import the project (the editable install of the venv)
            got = c.run(lambda: __import__("scenarios.study.execute").__name__)
            assert sorted(got.values()) == ["scenarios"] * n

    def stop(self) -> None:
        """Workers first, then the scheduler: SIGINT, and SIGKILL after 5 s."""
        for group in (self.workers, self.procs[:1]):
            for p in group:
                if p.poll() is None:
                    p.send_signal(signal.SIGINT)
            for p in group:
                try:
                    p.wait(timeout=5)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait(timeout=5)
        self.log.close()


@pytest.fixture
def cluster(tmp_path):
    c = Cluster(tmp_path)
    try:
        yield c
    finally:
        c.stop()


def test_real_cluster_by_address_equals_in_process(tmp_path, cluster, reference):
    path, ref = reference
    p = subprocess.run(
        [sys.executable, str(ROOT / "scenarios/study.py"), str(path), "--out",
         str(tmp_path / "cl"), "--scheduler", cluster.address],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert p.returncode == 0, p.stderr
    assert "cluster_small: 240 runs; 20 chunks computed" in p.stdout
    assert rows(tmp_path / "cl").equals(ref)


def test_killed_worker_loses_nothing_and_duplicates_nothing(tmp_path, cluster, reference):
    path, ref = reference
    spec = load_study(path)
    out = tmp_path / "cl"
    cmd = [sys.executable, str(ROOT / "scenarios/study.py"), str(path), "--out", str(out),
           "--scheduler", cluster.address]  # fmt: skip
    client = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while not list(out.glob("part-*.parquet")) and time.monotonic() < deadline:
            time.sleep(0.002)
        parts_at_kill = len(list(out.glob("part-*.parquet")))
        victim = cluster.workers[0]
        assert victim.poll() is None
        os.kill(victim.pid, signal.SIGKILL)
        victim.wait(timeout=10)
        _, stderr = client.communicate(timeout=120)
    finally:
        if client.poll() is None:
            client.kill()
            client.wait(timeout=10)
    assert 1 <= parts_at_kill < len(spec.chunks())
    if client.returncode != 0:  # the study stopped: resume finishes it
        assert "--resume" in stderr or "error" in stderr
        r = subprocess.run([*cmd, "--resume"], capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stderr
    table = read_dataset(out)
    assert sorted(table.column("run").to_pylist()) == list(range(spec.total_runs))
    assert rows(out).equals(ref)
