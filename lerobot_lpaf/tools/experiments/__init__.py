"""Experiments: ``lpaf-reproduce`` (plan, parts, report, publish, ship, provenance) and ``lpaf-combine`` (several seeds)."""
