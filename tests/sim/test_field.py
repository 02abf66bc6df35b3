"""Tests of the scene families: the field preset, calibration error, designation kinds, shapes."""

from __future__ import annotations

import filecmp
import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from rovertrack.calib.rig import Rig
from rovertrack.cli.main import cli
from rovertrack.datasets import open_traverse, validate_traverse
from rovertrack.errors import ConfigError
from rovertrack.geometry import apply, invert
from rovertrack.sim.config import DESIGNATION_KINDS, load_config
from rovertrack.sim.field import field_values
from rovertrack.sim.scenario import simulate

#: A reduced field: 128 px images, a 12 m field at 4 cm, a 5 m approach in 1 m steps.
FAST = [
    "rover.mast_width_px=128",
    "rover.mast_height_px=128",
    "rover.haz_width_px=128",
    "rover.haz_height_px=128",
    "terrain.size_m=12",
    "terrain.resolution_m=0.04",
    "terrain.max_rock_diameter_m=0.8",
    "scenario.target_range_m=5",
    "scenario.step_m=1",
    "scenario.panorama_offset_px=[15, 8]",
    "scenario.base_placement_moves=1",
]
SEED = 2


@pytest.fixture(scope="module")
def field(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The field preset simulated from the command line (as a user would)."""
    out = tmp_path_factory.mktemp("field") / "f"
    sets = [arg for item in FAST for arg in ("--set", item)]
    res = CliRunner().invoke(
        cli, ["simulate", str(out), "--preset", "field", "--seed", str(SEED), "-q", *sets]
    )
    assert res.exit_code == 0, res.output
    return out


def test_the_field_preset_simulates_validates_and_records_its_draws(field: Path) -> None:
    res = CliRunner().invoke(cli, ["validate", str(field)])
    assert res.exit_code == 0, res.output
    report = validate_traverse(field)
    assert report.ok, report.format()
    prov = yaml.safe_load((field / "traverse.yaml").read_text())["provenance"]
    drawn = field_values(SEED)
    params = prov["parameters"]
    assert params["name"] == "field"
    for section, values in drawn.items():
        for key, value in values.items():
            assert params[section][key] == value, f"{section}.{key}"
    assert set(prov["albedo_photos"]) == {"ground", "rocks"}


def test_a_field_seed_is_deterministic(field: Path, tmp_path: Path) -> None:
    again = simulate(load_config("field", seed=SEED, overrides=FAST), tmp_path / "f").path
    cmp = filecmp.dircmp(field, again)
    assert not cmp.diff_files and not cmp.left_only and not cmp.right_only
    for sub in ("images", "depth"):
        for cam in (field / sub).iterdir():
            same = filecmp.cmpfiles(cam, again / sub / cam.name, [p.name for p in cam.iterdir()])
            assert not same[1] and not same[2], (sub, cam.name, same[1])


def test_different_seeds_draw_different_worlds() -> None:
    draws = [field_values(s) for s in range(40)]
    for section in ("render", "rover"):
        for key in draws[0][section]:
            values = {repr(d[section][key]) for d in draws}
            assert len(values) == 40, f"{section}.{key} repeats"
    assert {d["scenario"]["designation_kind"] for d in draws} == set(DESIGNATION_KINDS)
    elevation = np.degrees([d["render"]["sun_elevation_rad"] for d in draws])
    assert elevation.min() >= 15.0 and elevation.max() <= 70.0
    head = [np.degrees(np.linalg.norm(d["rover"]["mast_head_rotation_rad"])) for d in draws]
    stereo = [np.degrees(np.linalg.norm(d["rover"]["mast_stereo_rotation_rad"])) for d in draws]
    haz = [np.degrees(np.linalg.norm(d["rover"]["haz_rotation_rad"])) for d in draws]
    assert min(head) >= 0.2 and max(head) <= 0.5
    assert max(stereo) <= 0.02
    assert min(haz) >= 0.3 and max(haz) <= 1.0
    assert max(np.linalg.norm(d["rover"]["haz_offset_m"]) for d in draws) <= 0.01
    # The draws become the config; what a user sets wins over them.
    a, b = load_config("field", seed=1), load_config("field", seed=2)
    assert a.render != b.render and a.rover != b.rover
    c = load_config(
        "field", seed=1, overrides=["render.haze=0", "scenario.designation_kind=ground"]
    )
    assert c.render.haze == 0.0 and c.scenario.designation_kind == "ground"
    assert c.render.sun_elevation_rad == a.render.sun_elevation_rad
    with pytest.raises(ConfigError, match="seed"):
        field_values(-1)


def test_the_field_preset_and_its_keys_on_the_command_line() -> None:
    res = CliRunner().invoke(cli, ["simulate", "--list-keys", "--preset", "field", "--seed", "3"])
    assert res.exit_code == 0, res.output
    for key in (
        "render.albedo_source = skimage",
        "render.haze",
        "terrain.rock_shapes",
        "rover.mast_head_rotation_rad",
        "rover.pan_bias_rad",
        "scenario.designation_kind",
    ):
        line = next(ln for ln in res.output.splitlines() if ln.startswith(key))
        assert "#" in line, line  # its range is printed beside it
    res = CliRunner().invoke(
        cli, ["simulate", "--list-keys", "--preset", "field", "--set", "render.haze=2"]
    )
    assert res.exit_code == 2 and "render.haze" in res.output and "0.99" in res.output


@pytest.mark.parametrize(
    ("item", "words"),
    [
        ("scenario.designation_kind=boulder", "rock_face, rock_top, pebble, ground"),
        ("terrain.rock_shapes=[0, 0, 0, 0]", "round, slab, block, buried"),
        ("terrain.rock_shapes=[1, 0]", "4 values"),
        ("rover.mast_stereo_rotation_rad=[0.01, 0, 0]", "0.005 rad"),
        ("rover.pan_bias_rad=0.2", "[-0.05, 0.05]"),
        ("render.albedo_texel_m=0", "metres per texel"),
        ("render.albedo_source=''", "folder"),
    ],
)
def test_bad_scene_family_values_are_one_line_errors(item: str, words: str) -> None:
    with pytest.raises(ConfigError, match=r"^[^\n]+$") as err:
        load_config("field", overrides=[item])
    assert item.split("=")[0] in str(err.value) and words in str(err.value)


def test_calibration_error_renders_but_is_not_logged(tmp_path: Path) -> None:
    """A mast head turned 0.6 deg about its vertical and a pan zero offset of 0.2 deg move the
    true target ~ f (0.6 + 0.2 cos tilt) deg across the image from where the logged (nominal)
    models put it, and the logged rig is that of a traverse without the errors."""
    zero = [
        "scenario.drift_fraction=0",
        "scenario.heading_drift_rad_per_m=0",
        "scenario.pointing_sigma_rad=0",
        "scenario.encoder_sigma_rad=0",
        "scenario.base_placement_moves=0",
    ]
    angle, bias = math.radians(0.6), math.radians(0.2)
    errors = [f"rover.mast_head_rotation_rad=[0, 0, {angle}]", f"rover.pan_bias_rad={bias}"]
    cfg = load_config("small", seed=3, overrides=[*FAST[:4], *zero, *errors])
    nominal_cfg = load_config("small", seed=3, overrides=[*FAST[:4], *zero])
    err_path = simulate(cfg, tmp_path / "err").path
    nom_path = simulate(nominal_cfg, tmp_path / "nom").path
    tr = open_traverse(err_path)
    # The logged rig (frames, joints, camera models) is the calibrated one, as without errors.
    docs = [yaml.safe_load((p / "traverse.yaml").read_text()) for p in (err_path, nom_path)]
    assert docs[0]["rover"] == docs[1]["rover"]
    models = sorted(p.name for p in (nom_path / "cameras").iterdir())
    assert filecmp.cmpfiles(err_path / "cameras", nom_path / "cameras", models)[0] == models
    assert tr.target_world is not None
    f = 64.0 / math.tan(math.radians(22.5))  # px, the 128 px Navcam's focal length
    shifts = []
    for c in tr.captures:
        if c.camera != "mast_left" or c.target_visibility != "visible":
            continue
        assert c.target_pixel_true is not None and c.T_world_from_rover_true is not None
        model = tr.camera_model(c, "rover", "estimated")  # the logged angles, nominal rig
        p = model.project(apply(invert(c.T_world_from_rover_true), tr.target_world))
        shifts.append((*(np.asarray(c.target_pixel_true) - p), c.tilt_measured_rad, c.stage))
    d = np.array([s[:3] for s in shifts], dtype=float)
    assert len(d) >= 4
    # A positive yaw of the head (about the tilt frame's z, the camera's down axis) turns the
    # camera right by the angle, the pan offset (about the rover's z) by its cosine with the
    # tilt: the target moves left by f times that (distortion and near-range parallax aside).
    np.testing.assert_allclose(d[:, 0], -f * (angle + bias * np.cos(d[:, 2])), rtol=0.08)
    assert np.all(np.abs(d[:, 1]) < 0.3 * f * (angle + bias))


def test_rig_errors_move_the_cameras_as_specified() -> None:
    from rovertrack.geometry.rotations import rotvec_from_R
    from rovertrack.sim.rover import RigErrors, default_rig

    rot = (0.002, -0.003, 0.004)
    stereo = (1e-4, -2e-4, 5e-5)
    nominal = default_rig()
    true = default_rig(
        errors=RigErrors(
            mast_head_rotation_rad=rot,
            mast_head_offset_m=(0.001, 0.002, -0.001),
            mast_stereo_rotation_rad=stereo,
            haz_rotation_rad=(0.0, 0.01, 0.0),
            haz_offset_m=(0.0, 0.0, 0.01),
        )
    )

    def T(rig: Rig, cam: str, frame: str) -> np.ndarray:
        return rig.T_from_camera(cam, frame)

    # The right camera against the left: the stereo error exactly (in camera axes).
    rel_n = invert(T(nominal, "mast_left", "tilt")) @ T(nominal, "mast_right", "tilt")
    rel_t = invert(T(true, "mast_left", "tilt")) @ T(true, "mast_right", "tilt")
    d = rotvec_from_R(rel_n[:3, :3].T @ rel_t[:3, :3])
    np.testing.assert_allclose(d, stereo, atol=1e-9)
    # The midpoint of the head moves by the offset; the pair turns by the head's rotation.
    mid_n = 0.5 * (T(nominal, "mast_left", "tilt") + T(nominal, "mast_right", "tilt"))[:3, 3]
    mid_t = 0.5 * (T(true, "mast_left", "tilt") + T(true, "mast_right", "tilt"))[:3, 3]
    np.testing.assert_allclose(mid_t - mid_n, (0.001, 0.002, -0.001), atol=1e-12)
    left_n, left_t = T(nominal, "mast_left", "tilt"), T(true, "mast_left", "tilt")
    turn = rotvec_from_R(left_t[:3, :3] @ left_n[:3, :3].T)  # in the tilt frame
    np.testing.assert_allclose(np.linalg.norm(turn), np.linalg.norm(rot), rtol=0.1)
    haz_n, haz_t = T(nominal, "hazcam_front_left", "rover"), T(true, "hazcam_front_left", "rover")
    tilt = rotvec_from_R(haz_t[:3, :3] @ haz_n[:3, :3].T)
    np.testing.assert_allclose(tilt, (0.0, 0.01, 0.0), atol=1e-12)
    zero = default_rig(errors=RigErrors())
    for cam in nominal.cameras:
        frame = "tilt" if cam.startswith("mast") else "rover"
        np.testing.assert_allclose(T(zero, cam, frame), T(nominal, cam, frame), atol=1e-15)


def test_a_field_traverse_is_recognised_and_lists_every_scene_key(field: Path) -> None:
    from rovertrack.sim.scenario import made_with

    cfg = load_config("field", seed=SEED, overrides=FAST)
    assert made_with(field, cfg)
    assert not made_with(field, load_config("field", seed=SEED + 1, overrides=FAST))
    params = yaml.safe_load((field / "traverse.yaml").read_text())["provenance"]["parameters"]
    for key in ("albedo_source", "albedo_texel_m", "albedo_seed", "mipmap", "haze"):
        assert key in params["render"]
    assert "pebble_diameter_m" in params["scenario"] and "tilt_bias_rad" in params["rover"]


def test_an_albedo_folder_that_is_not_there_is_exit_2_and_writes_nothing(tmp_path: Path) -> None:
    out = tmp_path / "t"
    sets = [arg for item in FAST for arg in ("--set", item)]
    bad = tmp_path / "no_such_folder"
    res = CliRunner().invoke(
        cli,
        ["simulate", str(out), "--preset", "field", *sets, "--set", f"render.albedo_source={bad}"],
    )
    assert res.exit_code == 2
    assert "render.albedo_source" in res.output and str(bad) in res.output
    assert len(res.output.strip().splitlines()) == 1
    assert not out.exists()
