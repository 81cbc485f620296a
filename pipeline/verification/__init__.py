"""Independent numpy verification of planned centroidal horizons."""
from pipeline.verification.centroidal import DEFAULT_TOLERANCES, VerificationReport, verify_solution

__all__ = ["DEFAULT_TOLERANCES", "VerificationReport", "verify_solution"]
