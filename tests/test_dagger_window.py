"""augment.recover_through_window (ours): a recovery on a large-slope terrain cannot stop at a
rejoin before the cycle that leaves the large slope."""
import numpy as np

from pipeline.oracle.dagger import rejoined
from pipeline.terrain import TerrainConfig, sample_terrain, terrain_rows
from stages.augment import window_end


def test_no_rejoin_before_the_window_end():
    gt = {3: ([0.5, 0, 0.8, 0.3, 0, 0, 0, 0, 0], [0.6, 0.1, 0.0]), 5: ([0.9, 0, 0.8, 0.3, 0, 0, 0, 0, 0], [1.0, 0.1, 0.0])}
    ref = {"cycles": gt, "position": 0.03, "velocity": 0.1}
    row = lambda c: {"cycle": c, "success": True, "x_terminal": gt[c][0], "footstep": gt[c][1]}  # noqa: E731
    assert rejoined(row(3), ref) and rejoined(row(5), ref)
    assert not rejoined(row(3), {**ref, "not_before": 5}) and rejoined(row(5), {**ref, "not_before": 5})


def test_window_end_is_two_cycles_after_the_large_step():
    t = sample_terrain(TerrainConfig(counts={"large": 1}, n_steps=8, large_first_step=3, large_last_step=3),
                       "large", "large-w", np.random.default_rng(0))
    assert t.large_step == 3 and window_end(terrain_rows(t)) == 5
    m = sample_terrain(TerrainConfig(counts={"moderate": 1}, n_steps=5), "moderate", "m-w", np.random.default_rng(0))
    assert window_end(terrain_rows(m)) == -1
