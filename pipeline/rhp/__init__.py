"""Receding-horizon planning: the loop, per-cycle records, the shard worker and its schemas.

Horizon convention: the execution horizon is one step; `prediction_steps` more steps follow, so
"baseline with 1 prediction step" is a 2-step NLP and the execution horizon alone is
prediction_steps = 0 (a 1-step NLP)."""
from pipeline.rhp.cycle import clear_nlp_cache, get_nlp
from pipeline.rhp.loop import RHPConfig, run_episode


def __getattr__(name):  # the rollout worker's parquet schemas need pyarrow: imported on first use
    if name in ("CYCLE_SCHEMA", "EPISODE_SCHEMA", "SCHEMAS", "TRAJECTORY_SCHEMA", "rollout_episode_task"):
        from pipeline.rhp import rollout  # (the slim planner imports pipeline.rhp.loop without pyarrow)

        return getattr(rollout, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["RHPConfig", "clear_nlp_cache", "get_nlp", "run_episode", "CYCLE_SCHEMA", "EPISODE_SCHEMA",
           "SCHEMAS", "TRAJECTORY_SCHEMA", "rollout_episode_task"]
