"""Solver options the user passes are all checked before work, the ones the project also sets
(print_level, sb) included, and options IPOPT accepts but cannot run (a linear solver not built
here) are refused too."""
import pytest

from pipeline.checks import ConfigError
from pipeline.solvers import SolverConfig


@pytest.mark.parametrize("key,value", [("print_level", 99), ("sb", "maybe"), ("linear_solver", "ma27")])
def test_user_solver_options_are_checked_naming_the_key(key, value):
    with pytest.raises(ConfigError, match=f"solver.extra.{key}"):
        SolverConfig(extra={key: value})


def test_valid_user_options_that_the_project_also_sets_pass():
    SolverConfig(extra={"print_level": 3, "sb": "yes", "linear_solver": "mumps"})
