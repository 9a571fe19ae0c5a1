"""The calibration's choice of GSD, on the best F1s a trained model gave by GSD."""

from __future__ import annotations

from perception.train.calibrate import choose_gsd

# Best F1 by GSD of the 10 542-step run (docs/perception.md, "A long resumed stretch"):
# 25 held-out renders, real calibration tile 2.
RENDERS = {0.08: 0.9772, 0.1: 0.9883, 0.12: 0.9906, 0.14: 0.9898, 0.16: 0.9937, 0.2: 0.9732}
TILE_2 = {0.08: 0.9208, 0.1: 0.9673, 0.12: 0.9533, 0.14: 0.9528, 0.16: 0.9611, 0.2: 0.9161}


def test_the_worse_set_decides_so_renders_cannot_outvote_the_real_tile():
    worse = {g: min(RENDERS[g], TILE_2[g]) for g in RENDERS}
    assert choose_gsd(worse) == (0.1, 0.16)  # real frames best at 0.1; read as they are to 0.16
    mean = {g: (RENDERS[g] + TILE_2[g]) / 2 for g in RENDERS}
    assert choose_gsd(mean)[0] == 0.16  # what the mean chose: tile 2 0.6 points under its best


def test_a_coarser_gsd_within_the_tolerance_is_taken_for_its_speed():
    assert choose_gsd({0.1: 0.950, 0.12: 0.947, 0.16: 0.930}) == (0.12, 0.16)
    assert choose_gsd({0.1: 0.950, 0.12: 0.940, 0.16: 0.920}) == (0.1, 0.12)
