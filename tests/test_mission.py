import copy
import math

import numpy as np
import pytest
import yaml

from gcs.cli import main
from planning.frames import LocalFrame
from planning.mission_checks import parse_mission
from planning.mission_files import load_mission
from planning.problems import MissionError

from .conftest import MISSIONS, SHIPPED

BASE = {
    "name": "t",
    "workspace": {"corners": [{"lat": -33.87601, "lon": 151.191182}, {"lat": -33.875086, "lon": 151.192676}]},
    "obstacles": [{"label": "A", "kind": "pier", "east": 50, "north": 50, "radius": 1, "height": 16}],
    "start": {"east": 10, "north": 10, "up": 10},
    "goal": {"east": 120, "north": 90, "up": 10},
}


def problems_of(data):
    with pytest.raises(MissionError) as exc:
        parse_mission(data, "test.yaml")
    return exc.value.problems


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_missions_load(name):
    m = load_mission(MISSIONS / f"{name}.yaml")
    assert len(m.obstacles) == 12
    assert {o.label for o in m.obstacles} == {str(i) for i in range(1, 13)}
    kinds = {o.label: o.kind for o in m.obstacles}
    assert [kinds[k] for k in "1 3 5 6".split()] == ["pier"] * 4
    assert kinds["2"] == "pole" and kinds["4"] == "light_pole" and kinds["9"] == "tree"
    assert kinds["8"] == kinds["10"] == "power_pole"
    assert m.constraints.z_min == 7 and m.constraints.z_max == 15
    if name == "bridge-deck":  # two cameras stacked beside the piers, the third out of the way
        assert m.offsets.tolist() == [[2, -1.5, -1.5], [2, 1.5, 1.5], [-4, 0, 0]] and not m.reconfiguration.gaps
        assert [t.surface for t in m.inspect] == ["1", "3", "5", "6"]
    else:
        assert m.offsets.tolist() == [[0, 2, 0], [-2, -1, 0], [2, -1, 0]]


def test_geodetic_enu_round_trip_and_scale():
    f = LocalFrame(-33.87601, 151.191182, 0.0)
    e, n, u = f.to_enu(-33.875086, 151.192676)
    # 0.000924 deg of latitude is about 102.5 m; 0.001494 deg of longitude at 33.9 S is about 138.2 m
    assert float(n) == pytest.approx(102.5, abs=0.3)
    assert float(e) == pytest.approx(138.2, abs=0.3)
    lat, lon, alt = f.to_geodetic(e, n, u + 10.0)
    assert float(lat) == pytest.approx(-33.875086, abs=1e-8)
    assert float(lon) == pytest.approx(151.192676, abs=1e-8)
    assert float(alt) == pytest.approx(10.0, abs=1e-3)


def test_positions_may_be_given_as_lat_lon():
    d = copy.deepcopy(BASE)
    f = LocalFrame(-33.87601, 151.191182, 0.0)
    lat, lon, _ = f.to_geodetic(50.0, 50.0, 0.0)
    d["obstacles"][0] = {"label": "A", "kind": "pier", "lat": float(lat), "lon": float(lon), "radius": 1, "height": 16}
    m = parse_mission(d)
    assert np.allclose(m.obstacle_array()[0, :2], [50, 50], atol=1e-3)


@pytest.mark.parametrize("mutate, field, rule", [
    (lambda d: d.update(bogus=1), "bogus", "unknown key"),
    (lambda d: d["constraints"].update(z_min=16.0), "constraints.z_min", "below constraints.z_max"),
    (lambda d: d["constraints"].update(d_com=0.5, r_q=0.5), "constraints.d_com", "2*constraints.r_q"),
    (lambda d: d["obstacles"].append({"label": "B", "kind": "tree", "east": 500, "north": 5, "radius": 1, "height": 5}),
     "obstacles[1]", "inside the workspace"),
    (lambda d: d["obstacles"].append({"label": "B", "kind": "tree", "east": 11, "north": 11, "radius": 1, "height": 12}),
     "start", "inside obstacle 'B'"),
    (lambda d: d["constraints"].update(z_max=float("nan")), "constraints.z_max", "finite"),
    (lambda d: d["constraints"].update(r_q="50 cm"), "constraints.r_q", "valid number"),
    (lambda d: d["obstacles"][0].update(radius=-1), "obstacles[0].radius", "greater than 0"),
    (lambda d: d["obstacles"][0].update(kind="windmill"), "obstacles[0].kind", "Input should be"),
    (lambda d: d.update(reconfiguration={"gaps": [{"between": ["A", "Z"]}]}), "reconfiguration.gaps[0]", "names no obstacle"),
    (lambda d: d["start"].update(up=3), "start.up", "z_min"),
    (lambda d: d.update(formation={"offsets": [[0, 0.2, 0], [0, -0.2, 0]]}), "formation.offsets[1]", "2*r_q"),
])
def test_bad_missions_name_field_value_and_rule(mutate, field, rule):
    d = copy.deepcopy(BASE)
    d["constraints"] = {}
    mutate(d)
    probs = problems_of(d)
    assert any(p.field == field and rule in p.rule for p in probs), [str(p) for p in probs]


def test_non_mapping_and_bad_yaml(tmp_path):
    p = tmp_path / "m.yaml"
    p.write_text("- just\n- a list\n")
    with pytest.raises(MissionError, match="YAML mapping"):
        load_mission(p)
    p.write_text("name: [unclosed\n")
    with pytest.raises(MissionError, match="not valid YAML"):
        load_mission(p)
    p.write_text("!!python/object/apply:os.system ['echo pwned']\n")
    with pytest.raises(MissionError):
        load_mission(p)


def test_cli_bad_mission_exits_2_with_a_readable_error(tmp_path, capsys):
    d = copy.deepcopy(BASE)
    d["constraints"] = {"z_min": 20.0}
    p = tmp_path / "bad.yaml"
    p.write_text(yaml.safe_dump(d))
    code = main(["plan", str(p), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 2
    assert "constraints.z_min" in err and "20.0" in err and "Traceback" not in err
    assert main(["plan", str(tmp_path / "missing.yaml"), "--out", str(tmp_path / "o")]) == 2


def test_site_file_cannot_be_overridden(tmp_path):
    site = tmp_path / "s.site.yaml"
    site.write_text(yaml.safe_dump({"workspace": BASE["workspace"], "obstacles": BASE["obstacles"]}))
    d = {k: v for k, v in BASE.items() if k not in ("workspace",)}
    d["site"] = "s.site.yaml"
    p = tmp_path / "m.yaml"
    p.write_text(yaml.safe_dump(d))
    with pytest.raises(MissionError, match="given by the site file"):
        load_mission(p)
    del d["obstacles"]
    p.write_text(yaml.safe_dump(d))
    assert math.isclose(load_mission(p).obstacle_array()[0, 0], 50)
