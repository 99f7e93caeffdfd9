"""config.py: layer merge order, every validation error (source file and key path), radians."""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path

import pytest
import yaml

from armcap_cli import config as config_mod
from armcap_cli.config import load_config
from armcap_cli.errors import ConfigError

DEFAULT_YAML = config_mod.DEFAULT_CONFIG_PATH


def _leaves(node: dict, prefix: str = "") -> list[str]:
    out = []
    for key, value in node.items():
        if isinstance(value, dict):
            out.extend(_leaves(value, f"{prefix}{key}."))
        else:
            out.append(f"{prefix}{key}")
    return out


def _session_yaml(tmp_path: Path, text: str, folder: str = "sess") -> Path:
    path = tmp_path / folder / "session.yaml"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")
    return path


def _config_file(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "my.yaml"
    path.write_text(text, encoding="utf-8")
    return path


def _error(**kwargs) -> str:
    with pytest.raises(ConfigError) as info:
        load_config(**kwargs)
    return str(info.value)


# ---------------------------------------------------------------------------- the default file


def test_known_keys_are_exactly_the_leaves_of_default_yaml():
    default = yaml.safe_load(DEFAULT_YAML.read_text(encoding="utf-8"))
    assert config_mod.known_keys() == _leaves(default)  # same keys, same order


def _uncommented_keys(text: str) -> list[str]:
    """Leaf keys with no comment on their own line nor on any enclosing section's line."""
    key_line = re.compile(r"^(?P<indent> *)(?P<key>[A-Za-z_]\w*):(?P<rest>.*)$")
    stack: list[tuple[int, str, bool]] = []  # enclosing sections: (indent, key, commented)
    missing = []
    for line in text.splitlines():
        m = key_line.match(line)
        if not m:
            continue
        indent = len(m["indent"])
        while stack and stack[-1][0] >= indent:
            stack.pop()
        commented = "#" in m["rest"]
        if re.fullmatch(r"\s*(#.*)?", m["rest"]):  # nothing but a comment: a section
            stack.append((indent, m["key"], commented))
        elif not commented and not any(c for _, _, c in stack):
            missing.append(".".join([k for _, k, _ in stack] + [m["key"]]))
    return missing


def test_uncommented_keys_finds_a_bare_key():
    text = "a: 1  # ok\nb:\n  c: 2\n  d: 3  # ok\ne:  # section\n  f: 4\n"
    assert _uncommented_keys(text) == ["b.c"]


def test_every_default_key_has_a_comment_on_its_line_or_its_section():
    assert _uncommented_keys(DEFAULT_YAML.read_text(encoding="utf-8")) == []


def test_defaults_load_and_degrees_become_radians(settings):
    lim = settings.track.limits
    assert lim.theta_s_rad == pytest.approx((0.0, math.pi))
    assert lim.phi_s_rad == pytest.approx((math.radians(-45), math.radians(135)))
    assert lim.theta_e_rad == pytest.approx((0.0, math.radians(145)))
    assert lim.phi_e_rad == pytest.approx((math.radians(-90), math.radians(45)))
    assert lim.undefined_within_rad == pytest.approx(math.radians(10))
    assert settings.track.alpha_step_rad == pytest.approx(math.radians(2))
    assert settings.track.max_speed_rad_s == pytest.approx(math.radians(400))
    assert settings.track.max_accel_rad_s2 == pytest.approx(math.radians(4000))
    assert settings.checkerboard.inner_corners == (9, 6)
    assert isinstance(settings.segment.downsample, int)


def test_yaml_key_maps_radian_fields_to_degree_keys():
    assert config_mod.yaml_key("max_accel_rad_s2") == "max_accel_deg_s2"
    assert config_mod.yaml_key("max_speed_rad_s") == "max_speed_deg_s"
    assert config_mod.yaml_key("alpha_step_rad") == "alpha_step_deg"
    assert config_mod.yaml_key("square_mm") == "square_mm"


def test_set_degrees_are_converted():
    s = load_config(overrides=["track.limits.phi_s_deg=[-30, 90]",
                               "track.max_speed_deg_s=180"]).settings
    assert s.track.limits.phi_s_rad == pytest.approx((-math.pi / 6, math.pi / 2))
    assert s.track.max_speed_rad_s == pytest.approx(math.pi)


# ---------------------------------------------------------------------------- merge order


def test_merge_order_default_config_session_set(tmp_path, settings):
    config_file = _config_file(tmp_path, """
fps: 10
track: {alpha_step_deg: 3}
segment: {downsample: 4}
subject: {upper_arm_mm: 300}
""")
    session_yaml = _session_yaml(tmp_path, """
fps: 20
segment: {downsample: 2}
subject: {upper_arm_mm: 310, torso: {height_mm: 600}}
""")
    resolved = load_config(config_file, session_yaml, ["fps=40", "subject.upper_arm_mm=320"])
    s = resolved.settings
    assert s.fps == 40.0                                   # all four layers: --set wins
    assert s.subject.upper_arm_mm == 320.0                 # --set over session over config
    assert s.segment.downsample == 2                       # session over config
    assert s.track.alpha_step_rad == pytest.approx(math.radians(3))  # config over default
    assert s.subject.torso.height_mm == 600.0              # one nested key replaced ...
    assert s.subject.torso.radii_mm == settings.subject.torso.radii_mm  # ... its siblings kept
    assert s.subject.forearm_mm == settings.subject.forearm_mm
    assert s.triangulate == settings.triangulate
    assert s.calibration == settings.calibration
    assert resolved.origin["fps"] == "--set"
    assert resolved.origin["segment.downsample"] == "sess/session.yaml"
    assert resolved.origin["track.alpha_step_deg"] == str(config_file)
    assert resolved.origin["subject.forearm_mm"] == "configs/default.yaml"


def test_later_layers_win_without_set(tmp_path):
    config_file = _config_file(tmp_path, "fps: 10\n")
    session_yaml = _session_yaml(tmp_path, "fps: 20\n")
    assert load_config(config_file, session_yaml).settings.fps == 20.0
    assert load_config(config_file).settings.fps == 10.0
    assert load_config(None, session_yaml, ["fps=25"]).settings.fps == 25.0


def test_missing_session_yaml_is_no_layer(tmp_path, settings):
    assert load_config(None, tmp_path / "nope" / "session.yaml").settings == settings


def test_empty_files_are_empty_layers(tmp_path, settings):
    assert load_config(_config_file(tmp_path, ""), _session_yaml(tmp_path, "# nothing\n")
                       ).settings == settings


def test_repeated_set_last_wins():
    assert load_config(overrides=["fps=12", "fps=24"]).settings.fps == 24.0


def test_settings_are_frozen(settings):
    with pytest.raises(dataclasses.FrozenInstanceError):
        settings.fps = 1.0  # type: ignore[misc]


# ---------------------------------------------------------------------------- validation errors


def test_unknown_key_suggests_nearest(tmp_path):
    path = _session_yaml(tmp_path, "subject:\n  forarm_mm: 300\n")
    assert _error(session_yaml=path) == ("sess/session.yaml: unknown key subject.forarm_mm; "
                                         "did you mean subject.forearm_mm?")


def test_unknown_top_level_key_suggests_nearest():
    assert _error(overrides=["fsp=3"]) == "--set: unknown key fsp; did you mean fps?"


def test_unknown_nested_key_suggests_within_its_section(tmp_path):
    path = _config_file(tmp_path, "track:\n  limits:\n    theta_x_deg: [0, 90]\n")
    assert _error(config_file=path) == (f"{path}: unknown key track.limits.theta_x_deg; "
                                        "did you mean track.limits.theta_s_deg?")


def test_unknown_key_without_near_match_has_no_hint():
    assert _error(overrides=["zzzzzz=1"]) == "--set: unknown key zzzzzz"


def test_unknown_key_below_a_leaf_is_blamed_on_its_layer():
    # A leaf given as a mapping: the error names the layer that did it, not default.yaml.
    assert _error(overrides=["fps.x=1"]) == (
        "--set: fps must be a positive frame rate in frames per second, got {x: 1}")


@pytest.mark.parametrize(("text", "message"), [
    ("fps: fast\n", "fps must be a positive frame rate in frames per second, got 'fast'"),
    ("subject:\n  upper_arm_mm: true\n",
     "subject.upper_arm_mm must be a positive length in mm, got true"),
    ("subject:\n  shoulder_from_head_mm: [170, 230]\n",
     "subject.shoulder_from_head_mm must be three lengths in mm (x, y, z), got [170, 230]"),
    ("subject:\n  torso:\n    radii_mm: 170\n",
     "subject.torso.radii_mm must be two positive lengths in mm (x, z), got 170"),
    ("subject:\n  forearm_mm: -360\n",
     "subject.forearm_mm must be a positive length in mm, got -360"),
    ("subject:\n  forearm_mm: 0\n", "subject.forearm_mm must be a positive length in mm, got 0"),
    ("subject:\n  hand_skin_offset_mm: -2\n",
     "subject.hand_skin_offset_mm must be a length in mm in [0, 50], or auto, got -2"),
    ("subject:\n  hand_skin_offset_mm: 51\n",
     "subject.hand_skin_offset_mm must be a length in mm in [0, 50], or auto, got 51"),
    ("subject:\n  hand_skin_offset_mm: estimate\n",
     "subject.hand_skin_offset_mm must be a length in mm in [0, 50], or auto, got 'estimate'"),
    ("subject:\n  sleeve_sag_mm: -1\n",
     "subject.sleeve_sag_mm must be a length in mm in [0, 50], or auto, got -1"),
    ("subject:\n  sleeve_sag_mm: [auto]\n",
     "subject.sleeve_sag_mm must be a length in mm in [0, 50], or auto, got [auto]"),
    ("segment:\n  downsample: 0\n", "segment.downsample must be a whole number in [1, 64], got 0"),
    ("segment:\n  downsample: 65\n",
     "segment.downsample must be a whole number in [1, 64], got 65"),
    ("segment:\n  downsample: 2.5\n",
     "segment.downsample must be a whole number in [1, 64], got 2.5"),
    ("checkerboard:\n  inner_corners: [9, 1]\n",
     "checkerboard.inner_corners must be two whole numbers >= 2 (columns, rows), got [9, 1]"),
    ("segment:\n  skin:\n    r_min: 1.5\n",
     "segment.skin.r_min must be a chromaticity in [0, 1], got 1.5"),
    ("fps: .nan\n", "fps must be a positive frame rate in frames per second, got .nan"),
    ("fps:\n", "fps must be a positive frame rate in frames per second, got null"),
    ("triangulate:\n  refine: 1\n", "triangulate.refine must be true or false, got 1"),
    ("track:\n  cameras: up\n", "track.cameras must be one of both, left, right, got 'up'"),
    ("track:\n  alpha_step_deg: 0\n",
     "track.alpha_step_deg must be an angle in degrees in (0, 30], got 0"),
    ("track:\n  alpha_step_deg: 31\n",
     "track.alpha_step_deg must be an angle in degrees in (0, 30], got 31"),
    ("track:\n  limits:\n    theta_s_deg: [0, 200]\n",
     "track.limits.theta_s_deg must be two angles in degrees (min, max) in [0, 180], "
     "got [0, 200]"),
    ("track:\n  limits:\n    phi_e_deg: [45, -90]\n",
     "track.limits.phi_e_deg must be [min, max] with min < max, got [45, -90]"),
    ("segment:\n  skin:\n    g_min: 0.5\n",
     "segment.skin.g_min must be below segment.skin.g_max (0.36), got 0.5"),
    # The pair's other key is a default: the key this layer changed is the one named.
    ("segment:\n  hand:\n    max_area_px: 100\n",
     "segment.hand.max_area_px must be above segment.hand.min_area_px (120), got 100"),
    ("segment:\n  head:\n    min_area_px: 1e6\n",
     "segment.head.min_area_px must be an area in full-resolution px >= 0, got '1e6' (YAML "
     "reads this as text; write it with a point and a sign, e.g. 1.0e+6)"),
])
def test_bad_value_names_session_file_and_key_path(tmp_path, text, message):
    path = _session_yaml(tmp_path, text)
    assert _error(session_yaml=path) == f"sess/session.yaml: {message}"


def test_relation_error_blames_the_later_layer(tmp_path):
    path = _session_yaml(tmp_path, "segment:\n  hand:\n    min_area_px: 2000\n")
    assert _error(session_yaml=path, overrides=["segment.hand.max_area_px=1000"]) == (
        "--set: segment.hand.max_area_px must be above segment.hand.min_area_px (2000), got 1000")


def test_bad_value_in_set_names_set():
    assert _error(overrides=["subject.forearm_mm=-360"]) == (
        "--set: subject.forearm_mm must be a positive length in mm, got -360")


def test_bad_value_in_config_file_names_it(tmp_path):
    path = _config_file(tmp_path, "segment:\n  downsample: 0\n")
    assert _error(config_file=path) == (
        f"{path}: segment.downsample must be a whole number in [1, 64], got 0")


def test_range_edges_are_inclusive_where_promised():
    s = load_config(overrides=["track.alpha_step_deg=30", "segment.downsample=64",
                               "track.limits.theta_e_deg=[0, 180]"]).settings
    assert s.track.alpha_step_rad == pytest.approx(math.pi / 6)
    assert s.segment.downsample == 64
    assert s.track.limits.theta_e_rad == pytest.approx((0.0, math.pi))


def test_whole_float_is_accepted_for_int():
    assert load_config(overrides=["segment.downsample=4.0"]).settings.segment.downsample == 4


def test_section_given_as_scalar(tmp_path):
    path = _session_yaml(tmp_path, "subject: 5\n")
    assert _error(session_yaml=path) == "sess/session.yaml: subject must be a mapping, got 5"
    assert _error(overrides=["track.limits=3"]) == "--set: track.limits must be a mapping, got 3"


def test_invalid_yaml_gives_line(tmp_path):
    path = _session_yaml(tmp_path, "fps: 30\nsubject:\n  upper_arm_mm: 290\n   forearm_mm: 3\n")
    msg = _error(session_yaml=path)
    assert msg.startswith("sess/session.yaml: not valid YAML at line 4, column ")


def test_non_mapping_file(tmp_path):
    path = _config_file(tmp_path, "- fps\n- 30\n")
    assert _error(config_file=path) == f"{path}: must hold a mapping of settings, got list"


def test_missing_config_file(tmp_path):
    path = tmp_path / "absent.yaml"
    assert _error(config_file=path) == f"{path}: file not found"


@pytest.mark.parametrize("item", ["fps", "=3", " =3"])
def test_bad_set_syntax(item):
    assert _error(overrides=[item]) == (
        f"--set {item!r}: expected key.path=value, e.g. track.alpha_step_deg=1")


def test_bad_set_yaml_value():
    assert _error(overrides=["fps=[1"]) == "--set fps: value '[1' is not valid YAML"


def test_set_value_and_mapping_conflict():
    assert _error(overrides=["track=1", "track.cameras=left"]) == (
        "--set track.cameras: track is set both as a value and a mapping")


def test_set_value_is_parsed_as_yaml():
    s = load_config(overrides=["checkerboard.inner_corners=[7, 5]", "triangulate.refine=false",
                               "track.cameras=left"]).settings
    assert s.checkerboard.inner_corners == (7, 5)
    assert s.triangulate.refine is False
    assert s.track.cameras == "left"


# ---------------------------------------------------------------------------- dump


def test_dump_config_round_trips(tmp_path):
    session_yaml = _session_yaml(tmp_path, "fps: 25\nsubject: {torso: {height_mm: 500}}\n")
    resolved = load_config(None, session_yaml, ["track.limits.phi_s_deg=[-40, 130]"])
    text = config_mod.dump_config(resolved)
    assert text.splitlines()[0] == ("# armcap effective settings (merged: configs/default.yaml "
                                    "<- sess/session.yaml <- --set)")
    assert yaml.safe_load(text) == resolved.merged
    assert _leaves(yaml.safe_load(text)) == config_mod.known_keys()
    # Fed back as --config it reproduces the same settings.
    again = load_config(_config_file(tmp_path, text)).settings
    assert again == resolved.settings


def test_a_stage_key_can_hash_one_part_of_a_section():
    # Segmentation depends on Table 1 (a hand must end a legal arm) but on no other track
    # setting: its key holds `track.limits` alone, so the tracker's own settings leave it be.
    base = load_config().section("segment", "track.limits")
    assert set(base) == {"segment", "track.limits"}
    assert base["track.limits"]["theta_e_deg"] == [0, 145]
    other = load_config(overrides=["track.alpha_step_deg=4"]).section("segment", "track.limits")
    assert other == base
    flexed = load_config(overrides=["track.limits.theta_e_deg=[0, 150]"]).section(
        "segment", "track.limits")
    assert flexed != base


CLOTHES = ["hand_skin_offset_mm", "sleeve_sag_mm"]


@pytest.mark.parametrize("name", CLOTHES)
@pytest.mark.parametrize(("text", "value"), [("8", 8.0), ("0", 0.0), ("auto", "auto")])
def test_the_clothes_settings_are_a_length_or_auto(name, text, value):
    got = getattr(config_mod.load_config(overrides=[f"subject.{name}={text}"]).settings.subject,
                  name)
    assert got == value and type(got) is type(value)


@pytest.mark.parametrize("name", CLOTHES)
def test_the_track_stage_key_leaves_a_zero_clothes_setting_out_and_reads_the_rest(name):
    # Outputs tracked before the setting existed stay fresh at 0; 8 and 8.0 are one setting,
    # not two. The default sag is auto: it is in the key.
    from armcap_cli import pipeline

    def key(*overrides):
        paper = [f"subject.{n}=0" for n in CLOTHES]
        return pipeline._track_key_settings(config_mod.load_config(overrides=[*paper,
                                                                              *overrides]))

    assert not set(CLOTHES) & set(key()["subject"])
    assert key() == key(f"subject.{name}=0.0")
    assert key(f"subject.{name}=8") == key(f"subject.{name}=8.0")
    assert key(f"subject.{name}=8")["subject"][name] == 8.0
    assert key(f"subject.{name}=auto") != key() != key(f"subject.{name}=8")
    default = pipeline._track_key_settings(config_mod.load_config())["subject"]
    assert default["sleeve_sag_mm"] == "auto" and "hand_skin_offset_mm" not in default
