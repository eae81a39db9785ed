"""The workflow's sections are declared, not hand-validated: each is a frozen dataclass whose
keys carry their doc, type and bounds (``_spec``), built by the same ``gkin.core.config.build``
as a run configuration; ``from_dict`` only expands."""

import dataclasses

import pytest

from gkin.core.config import ConfigError, build
from gkin.study import workflow as W

SECTIONS = {"sweep": W.Sweep, "branches": W.Branches, "analysis": W.Analysis, "report": W.Report, "cluster": W.Cluster}


@pytest.mark.parametrize("section", SECTIONS)
def test_every_key_of_a_section_is_declared_with_its_doc(section):
    cls = SECTIONS[section]
    assert dataclasses.is_dataclass(cls) and cls.__dataclass_params__.frozen
    for f in dataclasses.fields(cls):
        assert f.metadata.get("doc"), f"[{section}] {f.name}: no doc"


def test_a_built_section_is_typed_and_frozen():
    b = build(W.Branches, {"at_strain": [0, 0.02], "conditions": ["blocked"]}, "branches")
    assert b.at_strain == (0.0, 0.02) and all(isinstance(x, float) for x in b.at_strain)
    assert b.conditions == ("blocked",) and b.increment == 0.01  # the declared default
    with pytest.raises(dataclasses.FrozenInstanceError):
        b.increment = 0.5  # type: ignore[misc]


@pytest.mark.parametrize(
    "section, table, message",
    [
        (
            "branches",
            {"at_strain": [0.01], "conditions": ["free"], "increment": 1.5},
            "increment = 1.5 in [branches]: must be < 1",
        ),
        ("cluster", {"workers": 0}, "workers = 0 in [cluster]: must be >= 1"),
        (
            "cluster",
            {"kind": "slurm", "cores": 4, "memory": "4GB", "processes": 8},
            "processes = 8 in [cluster]: must be <= cores = 4",
        ),
        ("sweep", {"seeds": [1], "replicas": 2}, "replicas = 2 in [sweep]: give seeds or replicas, not both"),
        ("sweep", {"seeds": []}, "seeds = [] in [sweep]: must list at least one value"),
        ("report", {"colour": "red"}, "colour = 'red' in [report]: unknown key (allowed: items, out)"),
    ],
)
def test_a_section_refuses_what_it_declares_wrong(section, table, message):
    with pytest.raises(ConfigError) as e:
        build(SECTIONS[section], table, section)
    assert str(e.value) == message
