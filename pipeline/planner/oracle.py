"""The oracle of the locally-guided RHP (thesis ch. 6): the release's networks, one per terrain
family (`oracle/oracle_<family>.safetensors` + `.json`, read by pipeline.oracle.network, numpy +
safetensors; a feature-layout mismatch is refused there with OracleLayoutError). The planner
hands the family's network to pipeline.rhp.cycle.predict_local_objective, which builds the 85 inputs
(pipeline.oracle.features, contact frame), calls `predict` and maps the 14 outputs back to the
world frame; anything with `predict(inputs (85,)) -> (14,)` can stand in for a network."""
from __future__ import annotations

from pathlib import Path


class UnknownFamilyError(ValueError):
    """The terrain's family has no oracle in the release (the message names the ones it has)."""


class ReleaseOracle:
    def __init__(self, networks: dict):
        self.networks = networks  # family -> OracleNetwork

    @classmethod
    def load(cls, folder: Path, families: list[str]) -> "ReleaseOracle":
        from pipeline.oracle.network import OracleNetwork

        return cls({f: OracleNetwork.load(Path(folder) / f"oracle_{f}.safetensors") for f in families})

    @property
    def families(self) -> list[str]:
        return sorted(self.networks)

    def network_for(self, family: str):
        """The network of the terrain's family; a terrain of another family (or none) is refused:
        its oracle and its eq. 26 slack would be another family's."""
        if family not in self.networks:
            raise UnknownFamilyError(f"terrain.family: got {family!r}; this release has oracles for "
                                     f"{self.families} (set the terrain's \"family\", or plan with mode='baseline')")
        return self.networks[family]
