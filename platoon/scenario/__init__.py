"""Scenario files: one schema for every road, YAML read safely, a `SimConfig` out.

    load(path) -> SimConfig     read and validate a file (single-lane or corridor form)
    parse(raw) -> SimConfig     validate a document already read (e.g. with overrides applied)
    read(path) -> document      the YAML document alone, within the size/depth/alias limits

Every problem is one `ScenarioError` (a `platoon.errors.UsageError`): "field: problem".
"""

from __future__ import annotations

from platoon.errors import ScenarioError
from platoon.scenario.document import parse_text, read
from platoon.scenario.load import load, parse

__all__ = ["ScenarioError", "load", "parse", "parse_text", "read"]
