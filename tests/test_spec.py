"""Show specs: the shipped paper scenarios load and make their formations; mistakes are named."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import SHOWS

from planner.errors import InputError
from planner.formation import make_formation
from planner.spec import load_spec, parse_spec

#: The paper's scenarios (UATG, table of results): spec -> (drones, formation transitions).
PAPER = {
    "numbers": (16, 3),
    "letters": (16, 4),
    "shapes": (43, 2),
    "butterfly": (66, 1),
    "worldcup": (389, 1),
    "car": (1008, 1),
    "picture": (1588, 1),
}


@pytest.mark.parametrize("name", sorted(PAPER))
def test_paper_scenarios_make_their_formations(name):
    drones, transitions = PAPER[name]
    spec = load_spec(SHOWS / f"{name}.toml")
    assert spec.fleet.drones == drones
    assert len(spec.steps) == transitions  # the paper counts one transition per formation
    for step in spec.steps:
        f = make_formation(step.formation, spec.base_dir)
        assert len(f) == step.formation.count <= drones
        assert f.min_spacing_m >= spec.limits.min_separation_m
        assert np.isfinite(f.points_m).all() and (f.points_m[:, 2] > 5.0).all()
    assert max(step.formation.count for step in spec.steps) == drones


def test_picture_scenario_uses_the_project_drawn_picture():
    from PIL import Image

    from gcs.artwork import EMBLEM_SIZE, emblem

    spec = load_spec(SHOWS / "picture.toml")
    path = spec.base_dir / spec.steps[0].formation.source
    with Image.open(path) as shipped:
        assert shipped.size == EMBLEM_SIZE == (449, 591)
        assert np.array_equal(np.asarray(shipped.convert("RGB")), np.asarray(emblem()))


MINIMAL = """
[fleet]
drones = 10
[[formation]]
kind = "shape"
shape = "star"
size_m = 20
"""


def error_for(text: str) -> str:
    with pytest.raises(InputError) as info:
        parse_spec(text, Path("show.toml"))
    message = str(info.value)
    assert "\n" not in message and message.startswith("show.toml: ")
    return message


def test_minimal_spec_defaults():
    spec = parse_spec(MINIMAL, Path("show.toml"))
    assert spec.limits.min_separation_m == 1.5
    assert spec.steps[0].formation.count == 10 and spec.steps[0].hold_s == 2.0


@pytest.mark.parametrize(
    "change, where, hint",
    [
        (("size_m = 20", "size_m = -3"), "formation[1].size_m", "above 0"),
        (("size_m = 20", 'size_m = "big"'), "formation[1].size_m", "number"),
        (('shape = "star"', 'shape = "star"\ncolour = "red"'), "formation[1].colour", "not a known key"),
        (("drones = 10", "drones = 0"), "fleet.drones", "at least 1"),
        (("size_m = 20", "size_m = 20\ndrones = 11"), "formation[1].drones", "at most 10"),
        (('kind = "shape"', 'kind = "hologram"'), "formation[1].kind", "use one of"),
        (("size_m = 20", 'size_m = 20\ncolor = "blurple"'), "formation[1].color", "#rrggbb"),
        (("size_m = 20", "size_m = 20\ncenter_m = [1, 2]"), "formation[1].center_m", "3 finite numbers"),
        (("[fleet]\ndrones = 10", "[limits]\nv_xy_mps = 0\n[fleet]\ndrones = 10"), "limits.v_xy_mps", "0.1 or more"),
        (("[fleet]\ndrones = 10", "[fleet]"), "fleet.drones", "is missing"),
        (("size_m = 20", "size_m = 20\nhold_s = -1"), "formation[1].hold_s", "at least 0"),
    ],
)
def test_spec_mistakes_name_the_key_and_the_fix(change, where, hint):
    old, new = change
    message = error_for(MINIMAL.replace(old, new, 1))
    assert where in message and hint in message


def test_spec_syntax_error_and_missing_file(tmp_path):
    assert "not valid TOML" in error_for("[fleet\ndrones = 3")
    with pytest.raises(InputError, match="file not found"):
        load_spec(tmp_path / "absent.toml")
