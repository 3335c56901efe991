"""``--precision auto`` on the CPU: chosen by a timed convolution, cached per machine, logged."""

from __future__ import annotations

import json
import logging

import pytest
import torch

from atloc import cpu, precision
from atloc.fileio import default_cache_dir


@pytest.fixture
def fake_timing(monkeypatch, tmp_path):
    """``set(fp32_s, bf16_s)``: what the timed forward pass reports; returns the list of dtypes it was timed in."""
    calls: list[torch.dtype] = []
    times: dict[torch.dtype, float] = {}

    def fake(dtype, repeats=5):
        calls.append(dtype)
        return times[dtype]

    def set_times(fp32: float, bf16: float) -> list[torch.dtype]:
        times[torch.float32], times[torch.bfloat16] = fp32, bf16
        return calls

    monkeypatch.setattr(precision, "time_resnet", fake)
    monkeypatch.setenv("ATLOC_CACHE_DIR", str(tmp_path))
    precision.cpu_precision_timing.cache_clear()
    yield set_times
    precision.cpu_precision_timing.cache_clear()


def test_auto_follows_the_measurement_not_the_flags(fake_timing, monkeypatch, caplog):
    monkeypatch.setattr(cpu, "cpu_flags", lambda: frozenset({"avx2", "avx512_bf16", "amx_bf16"}))
    fake_timing(fp32=0.010, bf16=0.020)  # flags promise bf16, the timing says it is emulated
    caplog.set_level(logging.INFO, logger="atloc.precision")
    assert precision.resolve_precision("auto", "cpu") == "fp32"
    assert "precision auto: fp32" in caplog.text and "0.50x" in caplog.text
    precision.cpu_precision_timing.cache_clear()
    monkeypatch.setattr(cpu, "cpu_flags", lambda: frozenset({"avx2"}))
    (default_cache_dir() / precision.PRECISION_CACHE).unlink()  # another machine
    fake_timing(fp32=0.030, bf16=0.010)  # no bf16 flag named, and bf16 3x faster: take it
    assert precision.resolve_precision("auto", "cpu") == "bf16"


def test_the_threshold(fake_timing):
    fake_timing(fp32=0.0119, bf16=0.010)  # 1.19x: not worth the rounding
    assert precision.resolve_precision("auto", "cpu") == "fp32"


def test_measured_once_per_machine_and_cached(fake_timing, tmp_path):
    calls = fake_timing(fp32=0.03, bf16=0.01)
    first = precision.cpu_precision_timing()
    assert len(calls) == 2 and first["choice"] == "bf16" and first["speedup"] == pytest.approx(3.0)
    saved = json.loads((tmp_path / precision.PRECISION_CACHE).read_text())
    assert saved["key"]["cpu"] == precision.cpu_model() and saved["key"]["threads"] == torch.get_num_threads()
    precision.cpu_precision_timing.cache_clear()  # a new process: reads the file, times nothing
    assert precision.cpu_precision_timing()["choice"] == "bf16" and len(calls) == 2


def test_stale_or_damaged_cache_is_measured_again(fake_timing, tmp_path):
    calls = fake_timing(fp32=0.03, bf16=0.01)
    path = tmp_path / precision.PRECISION_CACHE
    stale = {"fp32_ms": 1, "bf16_ms": 9, "speedup": 0.1, "choice": "fp32", "key": {"torch": "1.0"}}
    path.write_text(json.dumps(stale))
    assert precision.cpu_precision_timing()["choice"] == "bf16" and len(calls) == 2
    precision.cpu_precision_timing.cache_clear()
    path.write_text("{not json")
    assert precision.cpu_precision_timing()["choice"] == "bf16" and len(calls) == 4
    assert json.loads(path.read_text())["choice"] == "bf16"  # rewritten whole


def test_explicit_precisions_are_not_measured(fake_timing):
    calls = fake_timing(fp32=0.03, bf16=0.01)
    assert precision.resolve_precision("fp32", "cpu") == "fp32" and precision.resolve_precision("bf16", "cpu") == "bf16"
    assert calls == []
    with pytest.raises(ValueError, match="precision must be auto, bf16 or fp32"):
        precision.resolve_precision("fp16", "cpu")


def test_the_real_timing_runs_and_is_positive():
    assert 0 < precision.time_resnet(torch.float32, repeats=1) < 30
