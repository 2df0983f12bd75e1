"""`precision: auto` keeps bf16 only where a bf16 matmul is faster than fp32, and an explicit choice is kept."""

from __future__ import annotations

import pytest
import torch

from midas.train import precision
from midas.train.config import TrainConfig


@pytest.fixture
def speedup(monkeypatch: pytest.MonkeyPatch):
    """Pretend this CPU runs bf16 matmuls at a given speed relative to fp32."""

    def set_ratio(ratio: float) -> None:
        monkeypatch.setattr(precision, "cpu_bf16_speedup", lambda: ratio)

    return set_ratio


def test_auto_picks_fp32_on_a_cpu_that_emulates_bf16(speedup) -> None:
    speedup(0.01)
    assert precision.resolve_precision("auto", torch.device("cpu")) == "fp32"
    assert "auto" in precision.describe("auto", "fp32", torch.device("cpu"))


def test_auto_picks_bf16_where_it_is_faster(speedup) -> None:
    speedup(2.5)
    assert precision.resolve_precision("auto", torch.device("cpu")) == "bf16"


def test_an_explicit_choice_is_kept_and_a_slow_one_is_named(speedup) -> None:
    speedup(0.01)
    assert precision.resolve_precision("bf16", torch.device("cpu")) == "bf16"
    assert precision.resolve_precision("fp32", torch.device("cpu")) == "fp32"
    assert "precision=auto would pick fp32" in precision.describe("bf16", "bf16", torch.device("cpu"))


def test_autocast_of_a_resolved_precision() -> None:
    x = torch.randn(4, 4)
    with precision.autocast("bf16", torch.device("cpu")):
        assert (x @ x).dtype == torch.bfloat16
    with precision.autocast("fp32", torch.device("cpu")):
        assert (x @ x).dtype == torch.float32


def test_the_default_is_auto_and_typos_are_refused() -> None:
    assert TrainConfig().precision == "auto"
    with pytest.raises(ValueError, match="precision must be one of"):
        TrainConfig(precision="bf61")
    with pytest.raises(ValueError, match="precision must be one of"):
        precision.resolve_precision("fp16", torch.device("cpu"))


def test_the_probe_measures_a_positive_ratio() -> None:
    precision.cpu_bf16_speedup.cache_clear()
    assert precision.cpu_bf16_speedup() > 0.0
