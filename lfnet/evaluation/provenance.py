"""Provenance of a run: machine, device, threads, library versions and the commit (``run.json``, ``bench.json``)."""

from __future__ import annotations

import os
import platform
import subprocess
from pathlib import Path

import torch

__all__ = ["environment", "git_commit", "run_info"]


def environment(device: torch.device) -> dict:
    import numba

    info = {
        "device": str(device) if device.type == "cpu" else torch.cuda.get_device_name(device),
        "threads": torch.get_num_threads(),
        "numba_threads": numba.get_num_threads(),
        "cpu": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "torch": torch.__version__,
        "python": platform.python_version(),
    }
    try:
        info["load_average"] = os.getloadavg()
    except OSError:
        info["load_average"] = None
    return info


def git_commit(path: str | Path | None = None) -> dict:
    """``{"commit": sha or None, "dirty": bool or None}`` of the checkout holding ``path`` (default: lfnet's)."""
    import lfnet

    where = Path(path) if path is not None else Path(lfnet.__file__).resolve().parent
    try:
        sha = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=where, capture_output=True, text=True, timeout=10, check=True
        ).stdout.strip()
        st = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=where,
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        ).stdout
        return {"commit": sha, "dirty": bool(st.strip())}
    except (OSError, subprocess.SubprocessError) as exc:
        return {"commit": None, "dirty": None, "reason": f"not a git checkout ({type(exc).__name__})"}


def run_info(device: torch.device) -> dict:
    """Where and when a run happened: machine, device, threads, library versions, the commit."""
    import datetime

    return {
        "created": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
        "host": platform.node(),
        "platform": platform.platform(),
        **environment(device),
        **git_commit(),
    }
