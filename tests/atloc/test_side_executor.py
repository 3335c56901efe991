"""``atloc.side_executor``: the plots and the checkpoint digest of ``atloc eval`` drawn and hashed in another process."""

import os
import subprocess
import sys
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

from atloc import side_executor as sp
from atloc.errors import AtLocError
from atloc.fileio import file_digest
from atloc.plots import plot_trajectory


def test_inline_executor_runs_at_submit_and_carries_the_exception():
    done = sp.InlineExecutor().submit(divmod, 7, 2)
    assert done.done() and done.result() == (3, 1)
    failed = sp.InlineExecutor().submit(divmod, 1, 0)
    with pytest.raises(ZeroDivisionError):
        failed.result()


def test_the_side_process_draws_and_hashes_what_this_one_would(tmp_path):
    """Another process (its own pid), the same digest as here, a PNG for each plot."""
    data = tmp_path / "data.bin"
    data.write_bytes(os.urandom(3 << 20))
    t = np.cumsum(np.ones((20, 3)), axis=0)
    with sp.side_executor() as side:
        assert isinstance(side, ProcessPoolExecutor)
        assert side.submit(os.getpid).result() != os.getpid()
        digest = side.submit(file_digest, data)
        plot = side.submit(plot_trajectory, tmp_path / "a.png", t, t + 0.5, "7scenes", "a title")
        assert sp.result_of(digest, "hashing") == file_digest(data)
        assert sp.result_of(plot, "drawing") == tmp_path / "a.png"
    assert (tmp_path / "a.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_side_process_that_dies_is_one_line_naming_the_work(tmp_path):
    with sp.side_executor() as side:
        died = side.submit(os._exit, 3)
        with pytest.raises(AtLocError, match=r"^drawing x.png: the side process stopped \("):
            sp.result_of(died, "drawing x.png")


def test_without_processes_the_work_runs_here(monkeypatch):
    def refuse(*args, **kwargs):
        raise OSError(38, "Function not implemented")

    monkeypatch.setattr(sp, "ProcessPoolExecutor", refuse)
    side = sp.side_executor()
    assert isinstance(side, sp.InlineExecutor) and side.submit(os.getpid).result() == os.getpid()


def test_the_caller_never_imports_matplotlib(tmp_path):
    """What ``atloc eval`` relies on: handing ``plot_trajectory`` to the side process imports no matplotlib here."""
    code = ("import sys, numpy as np\nfrom atloc.side_executor import side_executor\nfrom atloc.plots import "
            "plot_trajectory\nt = np.zeros((3, 3))\nwith side_executor() as side:\n"
            f"    side.submit(plot_trajectory, {str(tmp_path / 'p.png')!r}, t, t, 'robotcar', 't').result()\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('matplotlib', 'torch')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]" and (tmp_path / "p.png").is_file()
