"""bench-rhp's default oracle: the final oracles of the store's LATEST augment artifact."""
import pytest

from benchmarks.rhp import default_oracle_dir


def test_default_oracle_dir_reads_the_stores_latest_augment(tmp_path):
    assert default_oracle_dir(tmp_path) is None  # no augment artifact
    (tmp_path / "augment" / "v1" / "final").mkdir(parents=True)
    (tmp_path / "augment" / "LATEST").write_text("v1\n")
    assert default_oracle_dir(tmp_path) == tmp_path / "augment" / "v1" / "final"
    (tmp_path / "augment" / "LATEST").write_text("../../etc\n")
    with pytest.raises(ValueError, match="bare version id"):
        default_oracle_dir(tmp_path)



def test_an_ipopt_variant_sets_solver_fields_and_ipopt_options_and_fails_before_work():
    """bench-solvers' --ipopt-variants: SolverConfig fields set, other keys IPOPT options, each
    checked by IPOPT when the variant is parsed (before any cycle is solved)."""
    from benchmarks.solvers import ipopt_variant
    from pipeline.checks import ConfigError
    from pipeline.solvers import SolverConfig

    base = SolverConfig(max_wall_time=5.0)
    label, cfg = ipopt_variant("loose-spral:tol=1e-4,linear_solver=spral", base)
    assert label == "loose-spral" and cfg.tol == 1e-4 and cfg.max_wall_time == 5.0
    assert cfg.extra == {"linear_solver": "spral"} and base.extra == {} and base.tol == 1e-6
    with pytest.raises(ConfigError, match="solver.extra.linear_solver"):
        ipopt_variant("hsl:linear_solver=ma27", base)  # not built into this IPOPT
    with pytest.raises(ConfigError, match="solver.tol"):
        ipopt_variant("x:tol=2", base)
    with pytest.raises(SystemExit, match="taken"):
        ipopt_variant("ipopt:tol=1e-4", base)
