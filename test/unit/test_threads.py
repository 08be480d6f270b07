"""The supervisor's BLAS thread limit (core/threads.py)."""

from __future__ import annotations

import subprocess
import sys

import pytest


def test_limit_blas_threads_sets_every_blas_pool_to_one_thread():
    pytest.importorskip("threadpoolctl")
    code = (
        "import numpy\n"
        "from threadpoolctl import threadpool_info\n"
        "from pulsatile_pump.core.threads import limit_blas_threads\n"
        "print(limit_blas_threads(1))\n"
        "pools = [p for p in threadpool_info() if p['user_api'] == 'blas']\n"
        "assert pools, 'no BLAS found'\n"
        "assert all(p['num_threads'] == 1 for p in pools), pools\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert "BLAS limited to 1 thread" in result.stdout
