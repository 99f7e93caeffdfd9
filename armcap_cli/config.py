"""Settings: configs/default.yaml <- --config FILE <- session.yaml <- --set, validated once.

The frozen dataclasses below are the schema: every key of default.yaml is a field here, its type
and range are checked here, and degrees in the YAML (`*_deg`, `*_deg_s`, `*_deg_s2`) become
radians in the dataclass (`*_rad`, `*_rad_s`, `*_rad_s2`). Stages receive these dataclasses,
never the raw mapping.
"""

from __future__ import annotations

import copy
import dataclasses
import difflib
import math
import re
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import yaml

from armcap_cli.errors import ConfigError

DEFAULT_CONFIG_PATH = Path(__file__).resolve().parent.parent / "configs" / "default.yaml"


def _spec(desc: str, lo: float | None = None, hi: float | None = None, *, lo_open: bool = False):
    """Field metadata: a human description and an allowed closed (or left-open) range."""
    return field(metadata={"desc": desc, "lo": lo, "hi": hi, "lo_open": lo_open})


def _positive(unit: str):
    return _spec(f"a positive {unit}", 0.0, None, lo_open=True)


# ---------------------------------------------------------------------------- schema


@dataclass(frozen=True)
class Checkerboard:
    inner_corners: tuple[int, int] = _spec("two whole numbers >= 2 (columns, rows)", 2, None)
    square_mm: float = _positive("length in mm")


@dataclass(frozen=True)
class Cylinder:
    """An elliptic cylinder with a vertical (camera y) axis, placed relative to the head point."""

    centre_from_head_mm: tuple[float, float, float] = _spec("three lengths in mm (x, y, z)")
    radii_mm: tuple[float, float] = _spec("two positive lengths in mm (x, z)", 0.0, None,
                                          lo_open=True)
    height_mm: float = _positive("length in mm")


@dataclass(frozen=True)
class Subject:
    upper_arm_mm: float = _positive("length in mm")
    forearm_mm: float = _positive("length in mm")
    shoulder_from_head_mm: tuple[float, float, float] = _spec("three lengths in mm (x, y, z)")
    torso: Cylinder = _spec("a mapping")
    head: Cylinder = _spec("a mapping")
    hand_skin_offset_mm: float | Literal["auto"] = _spec("a length in mm in [0, 50], or auto",
                                                         0.0, 50.0)
    sleeve_sag_mm: float | Literal["auto"] = _spec("a length in mm in [0, 50], or auto", 0.0, 50.0)


@dataclass(frozen=True)
class CalibrationSettings:
    min_views: int = _spec("a whole number >= 1", 1, None)
    detector: Literal["sb_then_classic", "sb", "classic"] = _spec("a detector name")
    drop_factor: float = _spec("a factor >= 1 (views above factor x median error are dropped)",
                               1.0, None)
    drop_min_px: float = _spec("a length in px >= 0", 0.0, None)
    joint_refinement: bool = _spec("true or false")
    fit_k3: bool = _spec("true or false")
    workers: int = _spec("a whole number >= 0 (0 = one per core)", 0, None)
    try_neighbour_boards: bool = _spec("true or false")
    subpix_window_fraction: float = _spec("a fraction in (0, 0.5] of the corner spacing", 0.0,
                                          0.5, lo_open=True)
    warn_rms_px: float = _positive("length in px")


@dataclass(frozen=True)
class SkinSettings:
    r_min: float = _spec("a chromaticity in [0, 1]", 0.0, 1.0)
    r_max: float = _spec("a chromaticity in [0, 1]", 0.0, 1.0)
    g_min: float = _spec("a chromaticity in [0, 1]", 0.0, 1.0)
    g_max: float = _spec("a chromaticity in [0, 1]", 0.0, 1.0)
    min_intensity: int = _spec("a sum R+G+B in [0, 765]", 0, 765)
    min_relative_intensity: float = _spec("a fraction in [0, 1] of the blob's median R+G+B",
                                          0.0, 1.0)
    hair_relative_intensity: float = _spec("a fraction in [0, 1] of the head's median R+G+B "
                                           "(0 = off)", 0.0, 1.0)
    balance_cameras: bool = _spec("true or false")
    balance_max_gain: float = _spec("a factor >= 1", 1.0, None)
    adapt_to_face: bool = _spec("true or false")
    adapt_max_widening: float = _spec("a chromaticity in [0, 0.2]", 0.0, 0.2)
    adapt_margin: float = _spec("a chromaticity in [0, 0.2]", 0.0, 0.2)
    adapt_to_clothes: bool = _spec("true or false")


@dataclass(frozen=True)
class BlobShape:
    min_area_px: float = _spec("an area in full-resolution px >= 0", 0.0, None)
    max_area_px: float = _positive("area in full-resolution px")
    max_elongation: float = _spec("a ratio of principal axes >= 1", 1.0, None)
    min_fill: float = _spec("a fraction in [0, 1] of the bounding ellipse", 0.0, 1.0)


@dataclass(frozen=True)
class SegmentSettings:
    downsample: int = _spec("a whole number in [1, 64]", 1, 64)
    min_cell_fill: float = _spec("a fraction in (0, 1] of a downsampled cell", 0.0, 1.0,
                                 lo_open=True)
    open_cells: bool = _spec("true or false")
    skin: SkinSettings = _spec("a mapping")
    head: BlobShape = _spec("a mapping")
    hand: BlobShape = _spec("a mapping")
    hand_centre: Literal["outline", "centroid", "coverage"] = _spec("a hand-centre method")
    body_template: bool = _spec("true or false")
    body_change_threshold: float = _positive("difference in grey levels")
    head_view_check: bool = _spec("true or false")
    hand_on_face: bool = _spec("true or false")
    head_area_tolerance: float = _spec("a fraction in (0, 1]", 0.0, 1.0, lo_open=True)
    search_margin_px: float = _positive("length in px")
    search_growth: float = _spec("a factor >= 1", 1.0, None)
    forget_after_misses: int = _spec("a whole number >= 1", 1, None)
    pair_max_reproj_px: float = _positive("length in px")
    min_torso_support: float = _spec("a fraction in [0, 1]", 0.0, 1.0)
    min_face_share: float = _spec("a fraction in [0, 1]", 0.0, 1.0)
    reach_tolerance_mm: float = _spec("a length in mm >= 0", 0.0, None)
    background_threshold: float = _positive("difference in grey levels")
    skin_change_threshold: float = _positive("difference in grey levels")
    skin_change_noise_factor: float = _spec("a factor >= 0", 0.0, None)
    closing_kernel_px: int = _spec("a whole number in [1, 99]", 1, 99)
    roi_margin_mm: float = _spec("a length in mm >= 0", 0.0, None)
    body_mask_margin_px: float = _spec("a length in px >= 0", 0.0, None)


@dataclass(frozen=True)
class TriangulateSettings:
    max_reproj_px: float = _positive("length in px")
    refine: bool = _spec("true or false")
    smooth_frames: int = _spec("a whole number of frames in [0, 30]", 0, 30)


@dataclass(frozen=True)
class AngleLimits:
    """Table 1 of the paper, in the contract's convention; YAML in degrees."""

    theta_s_rad: tuple[float, float] = _spec("two angles in degrees (min, max) in [0, 180]",
                                             0.0, math.pi)
    phi_s_rad: tuple[float, float] = _spec("two angles in degrees (min, max) in [-180, 180]",
                                           -math.pi, math.pi)
    theta_e_rad: tuple[float, float] = _spec("two angles in degrees (min, max) in [0, 180]",
                                             0.0, math.pi)
    phi_e_rad: tuple[float, float] = _spec("two angles in degrees (min, max) in [-180, 180]",
                                           -math.pi, math.pi)
    undefined_within_rad: float = _spec("an angle in degrees in [0, 90]", 0.0, math.pi / 2)


@dataclass(frozen=True)
class TrackSettings:
    cameras: Literal["both", "left", "right"] = _spec("a camera choice")
    alpha_step_rad: float = _spec("an angle in degrees in (0, 30]", 0.0, math.pi / 6,
                                  lo_open=True)
    arm_width_px: int = _spec("a whole number in [1, 99]", 1, 99)
    peak: Literal["sequence", "exhaustive", "slope"] = _spec("a peak-search method")
    limits: AngleLimits = _spec("a mapping")
    max_speed_rad_s: float = _positive("angular speed in deg/s")
    max_accel_rad_s2: float = _positive("angular acceleration in deg/s^2")
    collision_step_mm: float = _positive("length in mm")
    samples_per_segment: int = _spec("a whole number in [2, 10000]", 2, 10000)
    temporal_tolerance_rad: float = _spec("an angle in degrees in [0, 90]", 0.0, math.pi / 2)
    body_region_value: float = _spec("a value in [0, 1]", 0.0, 1.0)
    plateau_tolerance: float = _spec("a similarity difference in [0, 1]", 0.0, 1.0)
    match: Literal["soft", "binary"] = _spec("a matching method")
    arm_radius_mm: float = _positive("length in mm")
    prior_weight: float = _spec("a weight in [0, 1]", 0.0, 1.0)
    reach_slack_mm: float = _spec("a length in mm >= 0", 0.0, None)
    slide_cost: float = _spec("a similarity in [0, 1]", 0.0, 1.0)
    photo_weight: float = _spec("a weight in [0, 1]", 0.0, 1.0)
    photo_patch_px: int = _spec("a whole number in [1, 15]", 1, 15)
    photo_min_contrast: float = _spec("a grey-level spread >= 0", 0.0, None)
    photo_behind_mm: float = _spec("a length in mm >= 0", 0.0, None)
    estimate: Literal["auto", "best", "mean"] = _spec("an estimate: auto, best or mean")
    mean_temperature: float = _positive("similarity")


@dataclass(frozen=True)
class Settings:
    fps: float = _positive("frame rate in frames per second")
    checkerboard: Checkerboard = _spec("a mapping")
    subject: Subject = _spec("a mapping")
    calibration: CalibrationSettings = _spec("a mapping")
    segment: SegmentSettings = _spec("a mapping")
    triangulate: TriangulateSettings = _spec("a mapping")
    track: TrackSettings = _spec("a mapping")


# ---------------------------------------------------------------------------- names

_UNIT_SWAPS = (("_rad_s2", "_deg_s2"), ("_rad_s", "_deg_s"), ("_rad", "_deg"))


def yaml_key(field_name: str) -> str:
    """The YAML key of a dataclass field: radians in the core, degrees in the YAML."""
    for rad, deg in _UNIT_SWAPS:
        if field_name.endswith(rad):
            return field_name[: -len(rad)] + deg
    return field_name


def _is_degrees(key: str) -> bool:
    return any(key.endswith(deg) for _, deg in _UNIT_SWAPS)


def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def known_keys(cls: type = Settings, prefix: str = "") -> list[str]:
    """Every leaf key path of the schema, e.g. 'track.limits.theta_s_deg'."""
    out: list[str] = []
    hints = _hints(cls)
    for f in dataclasses.fields(cls):
        path = prefix + yaml_key(f.name)
        if dataclasses.is_dataclass(hints[f.name]):
            out.extend(known_keys(hints[f.name], path + "."))
        else:
            out.append(path)
    return out


# ---------------------------------------------------------------------------- loading


@dataclass(frozen=True)
class Layer:
    """One source of settings: where it came from (for messages) and its mapping."""

    source: str
    values: Mapping[str, Any]


def read_yaml_layer(path: Path, label: str | None = None) -> Layer:
    """Read a YAML mapping file as a config layer; errors name the file."""
    label = label or str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{label}: file not found") from None
    except OSError as exc:
        raise ConfigError(f"{label}: cannot read ({exc.strerror})") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        raise ConfigError(f"{label}: not valid YAML{where}: {getattr(exc, 'problem', exc)}") \
            from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{label}: must hold a mapping of settings, got {type(data).__name__}")
    return Layer(label, data)


def parse_set_option(item: str) -> tuple[str, Any]:
    """Parse one `--set key.path=value`; the value is read as YAML."""
    key, sep, raw = item.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ConfigError(f"--set {item!r}: expected key.path=value, e.g. track.alpha_step_deg=1")
    try:
        value = yaml.safe_load(raw) if raw.strip() else None
    except yaml.YAMLError:
        raise ConfigError(f"--set {key}: value {raw!r} is not valid YAML") from None
    return key, value


def set_layer(items: typing.Iterable[str]) -> Layer:
    """Turn repeated `--set key.path=value` options into one config layer."""
    values: dict[str, Any] = {}
    for item in items:
        key, value = parse_set_option(item)
        node = values
        parts = key.split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ConfigError(f"--set {key}: {part} is set both as a value and a mapping")
        node[parts[-1]] = value
    return Layer("--set", values)


def _check_known(layer: Layer) -> None:
    known = known_keys()
    # Every ancestor of a leaf is a section, also one that holds only sections.
    sections = {k.rsplit(".", i)[0] for k in known for i in range(1, k.count(".") + 1)}
    known_set = set(known)

    def walk(node: Mapping[str, Any], prefix: str) -> None:
        for key, value in node.items():
            path = f"{prefix}{key}"
            if path in sections:
                if not isinstance(value, dict):
                    raise ConfigError(f"{layer.source}: {path} must be a mapping, got {value!r}")
                walk(value, path + ".")
            elif path not in known_set:
                candidates = [k for k in known if k.startswith(prefix)] or known
                near = difflib.get_close_matches(path, candidates, n=1, cutoff=0.5)
                hint = f"; did you mean {near[0]}?" if near else ""
                raise ConfigError(f"{layer.source}: unknown key {path}{hint}")

    walk(layer.values, "")


def merge_layers(layers: typing.Sequence[Layer]) -> tuple[dict[str, Any], dict[str, str]]:
    """Merge layers key by key, later over earlier; return the mapping and each leaf's source."""
    merged: dict[str, Any] = {}
    origin: dict[str, str] = {}

    def walk(dst: dict[str, Any], src: Mapping[str, Any], prefix: str, source: str) -> None:
        for key, value in src.items():
            path = prefix + str(key)
            # Record mappings too: a leaf given as a mapping is then blamed on its own layer.
            # Re-insert, so origin is ordered by last write and its sources come in layer order.
            origin.pop(path, None)
            origin[path] = source
            if isinstance(value, dict):
                if not isinstance(dst.get(key), dict):
                    dst[key] = {}
                walk(dst[key], value, path + ".", source)
            else:
                dst[key] = copy.deepcopy(value)

    for layer in layers:
        _check_known(layer)
        walk(merged, layer.values, "", layer.source)
    return merged, origin


def _describe(value: Any) -> str:
    # Flow style, so a list reads as in the YAML the user wrote: [0, 200], not "- 0 - 200".
    return repr(value) if isinstance(value, str) else yaml.safe_dump(
        value, default_flow_style=True).strip().removesuffix("\n...").replace("\n", " ")


def _convert_leaf(value: Any, hint: Any, meta: Mapping[str, Any], where: str, degrees: bool):
    desc = meta.get("desc", "a valid value")

    def fail() -> typing.NoReturn:
        hint = ""
        if isinstance(value, str) and re.fullmatch(r"[-+]?\d+(\.\d*)?[eE][-+]?\d+", value):
            # PyYAML follows YAML 1.1, where 1e6 is text; 1.0e+6 is the number.
            hint = " (YAML reads this as text; write it with a point and a sign, e.g. 1.0e+6)"
        raise ConfigError(f"{where} must be {desc}, got {_describe(value)}{hint}")

    def number(v: Any, kind: type) -> float | int:
        if isinstance(v, bool) or not isinstance(v, int | float):
            fail()
        if kind is int and not (isinstance(v, int) or float(v).is_integer()):
            fail()
        if isinstance(v, float) and not math.isfinite(v):
            fail()
        out = int(v) if kind is int else float(v)
        lo, hi = meta.get("lo"), meta.get("hi")
        check = math.radians(out) if degrees else out
        if lo is not None and (check < lo - 1e-12 or (meta.get("lo_open") and check <= lo)):
            fail()
        if hi is not None and check > hi + 1e-12:
            fail()
        return math.radians(out) if degrees else out

    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        for arg in typing.get_args(hint):
            try:
                return _convert_leaf(value, arg, meta, where, degrees)
            except ConfigError:
                pass
        fail()
    if origin is Literal:
        if value not in typing.get_args(hint):
            choices = ", ".join(typing.get_args(hint))
            raise ConfigError(f"{where} must be one of {choices}, got {_describe(value)}")
        return value
    if origin is tuple:
        args = typing.get_args(hint)
        if not isinstance(value, list | tuple) or len(value) != len(args):
            fail()
        return tuple(number(v, a) for v, a in zip(value, args, strict=True))
    if hint is bool:
        if not isinstance(value, bool):
            fail()
        return value
    if hint in (int, float):
        return number(value, hint)
    if hint is str:
        if not isinstance(value, str):
            fail()
        return value
    raise AssertionError(f"unsupported schema type {hint}")  # pragma: no cover


def _build(cls: type, values: Mapping[str, Any], origin: Mapping[str, str], prefix: str):
    hints = _hints(cls)
    kwargs = {}
    for f in dataclasses.fields(cls):
        key = yaml_key(f.name)
        path = prefix + key
        if key not in values:
            raise ConfigError(f"{DEFAULT_CONFIG_PATH.name}: missing key {path}")
        value = values[key]
        hint = hints[f.name]
        if dataclasses.is_dataclass(hint):
            kwargs[f.name] = _build(hint, value, origin, path + ".")
        else:
            where = f"{origin.get(path, 'config')}: {path}"
            kwargs[f.name] = _convert_leaf(value, hint, f.metadata, where, _is_degrees(key))
    return cls(**kwargs)


def _layer_order(origin: Mapping[str, str]) -> list[str]:
    """The sources that set something, in layer order (origin is ordered by last write)."""
    return list(dict.fromkeys(origin.values()))


def _check_relations(s: Settings, origin: Mapping[str, str]) -> None:
    """Cross-field checks that a single field's range cannot express."""
    def where(path: str) -> str:
        return f"{origin.get(path, 'config')}: {path}"

    rank = {source: i for i, source in enumerate(_layer_order(origin))}

    def check_below(lo_path: str, hi_path: str, lo: float, hi: float) -> None:
        if lo < hi:
            return
        # Blame the key of the later layer: that is the one the user changed.
        src_lo, src_hi = origin.get(lo_path, "config"), origin.get(hi_path, "config")
        if rank.get(src_hi, -1) > rank.get(src_lo, -1):
            raise ConfigError(f"{src_hi}: {hi_path} must be above {lo_path} ({lo:g}), "
                              f"got {hi:g}")
        raise ConfigError(f"{src_lo}: {lo_path} must be below {hi_path} ({hi:g}), got {lo:g}")

    skin = s.segment.skin
    for a in ("r", "g"):
        check_below(f"segment.skin.{a}_min", f"segment.skin.{a}_max",
                    getattr(skin, f"{a}_min"), getattr(skin, f"{a}_max"))
    for name in ("head", "hand"):
        shape = getattr(s.segment, name)
        check_below(f"segment.{name}.min_area_px", f"segment.{name}.max_area_px",
                    shape.min_area_px, shape.max_area_px)
    for name in ("theta_s", "phi_s", "theta_e", "phi_e"):
        lo, hi = getattr(s.track.limits, f"{name}_rad")
        if lo >= hi:
            raise ConfigError(f"{where(f'track.limits.{name}_deg')} must be [min, max] with "
                              f"min < max, got [{math.degrees(lo):g}, {math.degrees(hi):g}]")


def build_settings(merged: Mapping[str, Any], origin: Mapping[str, str]) -> Settings:
    """Validate a merged mapping and turn it into `Settings`; errors name source and key."""
    settings = _build(Settings, merged, origin, "")
    _check_relations(settings, origin)
    return settings


@dataclass(frozen=True)
class ResolvedConfig:
    """The validated settings plus the merged mapping they came from (for config.used.yaml)."""

    settings: Settings
    merged: Mapping[str, Any]
    origin: Mapping[str, str]

    def section(self, *names: str, without: typing.Iterable[str] = ()) -> dict[str, Any]:
        """The merged mapping of the given keys (used to hash a stage's inputs): top-level keys,
        or dotted paths to one part of a section ("track.limits"), kept under their path;
        leaving out the dotted keys `without` (settings of that section the stage never reads)."""
        out: dict[str, Any] = {}
        for name in names:
            value = self.merged
            for part in name.split("."):
                value = value[part]
            out[name] = copy.deepcopy(value)
        for path in without:
            name, _, key = path.rpartition(".")
            assert isinstance(out.get(name), dict) and key in out[name], f"no {path} to leave out"
            del out[name][key]
        return out


def load_config(config_file: Path | None = None, session_yaml: Path | None = None,
                overrides: typing.Iterable[str] = ()) -> ResolvedConfig:
    """Merge default <- --config <- session.yaml <- --set and validate.

    Raises
    ------
    ConfigError
        Naming the file (or `--set`) and the full key path of the first bad value.
    """
    layers = [read_yaml_layer(DEFAULT_CONFIG_PATH, "configs/default.yaml")]
    if config_file is not None:
        layers.append(read_yaml_layer(Path(config_file)))
    if session_yaml is not None and Path(session_yaml).exists():
        layers.append(read_yaml_layer(Path(session_yaml), _session_label(Path(session_yaml))))
    layers.append(set_layer(overrides))
    merged, origin = merge_layers(layers)
    return ResolvedConfig(build_settings(merged, origin), merged, origin)


def _session_label(path: Path) -> str:
    return f"{path.parent.name}/{path.name}" if path.parent.name else path.name


def dump_config(resolved: ResolvedConfig) -> str:
    """The merged settings as YAML text, with a header saying where each layer came from."""
    sources = _layer_order(resolved.origin)
    header = "# armcap effective settings (merged: " + " <- ".join(sources) + ")\n"
    return header + yaml.safe_dump(dict(resolved.merged), sort_keys=False)
