"""The oracle of the locally-guided RHP (thesis ch. 6): the release's networks, one per terrain
family (`oracle/oracle_<family>.safetensors` + `.json`, read by pipeline.oracle.network, numpy +
safetensors; a feature-layout mismatch is refused there with OracleLayoutError). The planner
hands the family's network to pipeline.rhp.loop.predict_local_objective, which builds the 85 inputs
(pipeline.oracle.features, contact frame), calls `predict` and maps the 14 outputs back to the
world frame; anything with `predict(inputs (85,)) -> (14,)` can stand in for a network."""
from __future__ import annotations

from pathlib import Path


class ReleaseOracle:
    def __init__(self, networks: dict, default_family: str):
        self.networks = networks  # family -> OracleNetwork
        self.default_family = default_family

    @classmethod
    def load(cls, folder: Path, families: list[str]) -> "ReleaseOracle":
        from pipeline.oracle.network import OracleNetwork

        nets = {f: OracleNetwork.load(Path(folder) / f"oracle_{f}.safetensors") for f in families}
        return cls(nets, families[0])

    def family_for(self, family: str) -> str:
        return family if family in self.networks else self.default_family

    def network_for(self, family: str):
        """The network of the terrain's family (the release's first family for any other)."""
        return self.networks[self.family_for(family)]
