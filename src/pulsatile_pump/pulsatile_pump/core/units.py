"""Unit conversions shared by the core, the nodes and the analysis (one definition)."""

LPM_PER_M3S = 60000.0
"""l/min per m³/s: topics carry SI flow (REP 103), config files and reports use l/min."""
