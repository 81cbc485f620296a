"""Versioned, integrity-checked artifact store."""
from pipeline.artifacts.store import Artifact, ArtifactError, ArtifactStore, sha256_file

__all__ = ["Artifact", "ArtifactError", "ArtifactStore", "sha256_file"]
