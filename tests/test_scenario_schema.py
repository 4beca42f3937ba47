"""The published JSON Schema of scenario files agrees with the loader (docs/scenarios.md)."""

from __future__ import annotations

import json

import pytest

from dvsa_gym.scenarios import SCENARIOS, SCHEMA_PATH, random_scenario

jsonschema = pytest.importorskip("jsonschema", reason="the dev extra installs jsonschema")

from test_scenarios import MALFORMED  # noqa: E402  (the malformed cases the loader refuses)

SCHEMA = json.loads(SCHEMA_PATH.read_text(encoding="utf-8"))
VALIDATOR = jsonschema.Draft202012Validator(SCHEMA)

CROSS_FIELD = {
    "is not valid JSON": "not JSON at all: no schema applies",
    "reference[1].t must be > reference[0].t = 0.0": "strictly increasing times compare entries",
    "reference[1].t must be <= duration = 2.0": "times within duration compare two fields",
}
"""Malformed cases that JSON Schema cannot express; the loader refuses them (test_scenarios)."""


def test_the_schema_is_a_valid_draft_2020_12_schema():
    jsonschema.Draft202012Validator.check_schema(SCHEMA)


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_the_schema_accepts_every_registered_scenario(name):
    VALIDATOR.validate(SCENARIOS[name].to_dict())


def test_the_schema_accepts_random_scenarios():
    import numpy as np

    rng = np.random.default_rng(0)
    for _ in range(200):
        VALIDATOR.validate(random_scenario(rng, 4, 2.0).to_dict())


def test_the_schema_accepts_the_docs_example():
    import re

    from test_scenarios import DOCS

    block = re.search(r"```json\n(.*?)```", DOCS.read_text(encoding="utf-8"), re.S).group(1)
    VALIDATOR.validate(json.loads(block))


@pytest.mark.parametrize(("content", "expected"), MALFORMED, ids=[e for _, e in MALFORMED])
def test_the_schema_rejects_every_malformed_case_it_can_express(content, expected):
    if expected in CROSS_FIELD:
        pytest.skip(f"not expressible in JSON Schema: {CROSS_FIELD[expected]}")
    assert not VALIDATOR.is_valid(json.loads(content))


def test_the_schema_names_every_field_the_loader_knows():
    from dvsa_gym.scenarios import schema

    top = set(SCHEMA["properties"])
    assert top == set(schema._SCENARIO_KEYS)
    segments = {
        branch["properties"]["kind"]["const"]: set(branch["properties"]) - {"kind", "t"}
        for branch in SCHEMA["$defs"]["segment"]["oneOf"]
    }
    for kind, (required, optional) in schema._REFERENCE_FIELDS.items():
        assert segments[kind] == set(required) | set(optional)
