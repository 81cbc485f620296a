"""The reliability figures of `make chaos`, small: every bad config rejected naming its key, every
corrupted file caught, a kill -9 mid-run redoing no finished shard."""
import random

from benchmarks import chaos


def test_random_bad_configs_are_rejected_naming_the_key(tmp_path):
    res = chaos.config_figures(30, random.Random(1), tmp_path)
    assert res["rejected_before_work"] == 30, res["accepted"]
    assert res["key_named"] == 30


def test_every_file_of_an_artifact_corrupted_in_turn_is_caught(tmp_path):
    res = chaos.corruption_figures(tmp_path)
    assert res["cases"] >= 12 and res["missed"] == []


def test_kill9_mid_run_redoes_no_finished_shard(tmp_path):
    res = chaos.kill_figures(1, random.Random(0), tmp_path)
    assert res["finished_shards_redone"] == 0 and res["published_equal_to_uninterrupted"] == 1
