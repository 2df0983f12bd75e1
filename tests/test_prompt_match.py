"""benchmarks/prompt_match.py: each T17 episode has five candidate containers (the start one left out) and the target
among them; a scene whose target crop *is* the prompt crop is matched every time, by any feature."""

from __future__ import annotations

from test_benchmark_helpers import load_benchmark

pm = load_benchmark("prompt_match")


def test_five_candidates_and_an_exact_copy_of_the_prompt_is_always_the_nearest() -> None:
    data = pm.episodes(2, "L1")
    assert all(scene.n_objects == 5 and 0 <= target < 5 for scene, _, target in data)
    for scene, prompt, target in data:
        scene.crops[target] = prompt.crops[0]
    assert pm.hit_rate(data, lambda c: c.float().flatten(1)) == [1.0, 1.0]
