"""Scenario families: ranges of P3 parameters, the scenario-conditioned observation, domain
randomisation and the generalist actor trained on it (docs/p3.md, "A family of scenarios")."""

from uav_twin.policies.family.spec import DEFAULT_FAMILY, Family, FamilyError, load_family

__all__ = ["DEFAULT_FAMILY", "Family", "FamilyError", "load_family"]
