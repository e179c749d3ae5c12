"""Independent checks of what the service publishes (no code shared with app.domain's geometry)."""

from app.verification.pairwise import Conflict, VolumeFormatError, conflicting_contracts, find_conflicts

__all__ = ["Conflict", "VolumeFormatError", "conflicting_contracts", "find_conflicts"]
