"""A killed sweep leaves no training running: its workers checkpoint and die with it, releasing
their locks."""

import os
import signal
import subprocess
import sys
import time

import pytest


def _children(pid: int) -> list[int]:
    out = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True).stdout
    return [int(x) for x in out.split()]


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split()[2] != "Z"
    except FileNotFoundError:
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="uses /proc and pgrep")
def test_sigkill_of_the_sweep_ends_its_workers(tmp_path):
    proc = subprocess.Popen(
        [sys.executable, "-m", "netmarl.cli", "sweep", "--root", str(tmp_path), "--scenarios",
         "cacc_catchup", "--algos", "ia2c,neurcomm", "--steps", "500000", "--workers", "2",
         "--no-progress"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 60
    while time.time() < deadline and not list(tmp_path.glob("cacc_catchup/*/seed0/train.csv")):
        time.sleep(0.5)  # wait until a worker is really training
    kids = _children(proc.pid)
    assert kids, "the sweep started no worker"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    deadline = time.time() + 20
    while time.time() < deadline and any(_alive(k) for k in kids):
        time.sleep(0.2)
    assert not any(_alive(k) for k in kids)
    training = [csv.parent for csv in tmp_path.glob("cacc_catchup/*/seed0/train.csv")]
    assert any(list((run / "checkpoints").glob("ckpt_*.pt")) for run in training)
