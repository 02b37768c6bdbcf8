"""The core values: rig, mount, frames, boards, detections, errors."""
import numpy as np
import pytest

from stereoloc import Board, CameraModel, Detection, Mount, StereoRig, ValidationError
from stereoloc.board import board_from_dict, board_to_dict
from stereoloc.frames import (T_from_Rt, T_G_cam_from_mount, axis_from_contact, contact_from_axis,
                              invert_T, mount_from_R_G_cam, orthonormalize, rot_y, transform_points)
from stereoloc.io.jsonio import dumps

K = np.array([[900.0, 0, 640], [0, 900.0, 360], [0, 0, 1]])


def cam(**kw):
    args = dict(K=K, dist=[-0.3, 0.1, 0.001, -0.001, -0.02], image_size=(1280, 720))
    args.update(kw)
    return CameraModel(**args)


def rig(**kw):
    return StereoRig(cam(), cam(), T_from_Rt(rot_y(0.5), [-0.12, 0, 0]), **kw)


def test_rig_derived_values():
    r = rig()
    assert r.baseline_m == pytest.approx(0.12)
    assert r.rotation_angle_deg == pytest.approx(0.5)
    assert np.allclose(r.T_left_right @ r.T_right_left, np.eye(4))
    R, T = r.opencv_R_T()
    assert T.shape == (3, 1)
    assert StereoRig.from_opencv(r.left, r.right, R, T) == r


def test_pixel_ray_round_trip():
    c = cam()
    uv = np.array([[0.0, 0.0], [640, 360], [1279, 719], [3.3, 700.7]])
    rays = c.rays_from_pixels(uv)
    assert np.abs(c.project(rays) - uv).max() < 1e-3


@pytest.mark.parametrize("kw, field", [
    (dict(K=np.diag([-900.0, 900, 1])), "left.K"),
    (dict(K=K.T), "left.K"),
    (dict(K=np.eye(2)), "left.K"),
    (dict(dist=[0.1, 0.2, 0.3]), "left.dist"),
    (dict(distortion_model="weird"), "left.distortion_model"),
])
def test_camera_validation_names_field(kw, field):
    with pytest.raises(ValidationError) as e:
        StereoRig(cam(name="left", **kw), cam(), T_from_Rt(np.eye(3), [-0.1, 0, 0]))
    assert e.value.field == field


def test_rig_validation():
    with pytest.raises(ValidationError, match="not orthonormal"):
        StereoRig(cam(), cam(), T_from_Rt(np.eye(3) * 1.01, [-0.1, 0, 0]))
    with pytest.raises(ValidationError, match="det -1"):
        StereoRig(cam(), cam(), T_from_Rt(np.diag([1.0, 1, -1]), [-0.1, 0, 0]))
    with pytest.raises(ValidationError, match="sizes differ"):
        StereoRig(cam(), cam(image_size=(640, 480)), T_from_Rt(np.eye(3), [-0.1, 0, 0]))
    with pytest.raises(ValidationError, match="baseline is zero"):
        StereoRig(cam(), cam(), np.eye(4))


def test_orthonormalize_projects_to_rotation():
    R = rot_y(3.0) + 1e-3
    Rn = orthonormalize(R)
    assert np.allclose(Rn.T @ Rn, np.eye(3), atol=1e-12) and np.linalg.det(Rn) > 0


def test_scaled_camera_keeps_rays():
    c = cam()
    h = c.scaled((640, 360))
    p = np.array([[0.3, -0.2, 4.0]])
    assert np.allclose((c.project(p) + 0.5) / 2 - 0.5, h.project(p))


def test_mount_signs():
    # pitch > 0 looks down: a point straight ahead on the optical axis is below the camera
    T = T_G_cam_from_mount(1.0, 10.0, 0.0)
    p = transform_points(T, [0, 0, 5.0])
    assert p[1] > -1.0 and p[2] > 0
    # roll > 0: right side down -> a point on the camera's +x axis is lower (larger y) in G
    T = T_G_cam_from_mount(1.0, 0.0, 10.0)
    assert transform_points(T, [1.0, 0, 0])[1] > -1.0
    assert mount_from_R_G_cam(T_G_cam_from_mount(1.2, 5.0, -2.0)[:3, :3]) == pytest.approx((5.0, -2.0))
    with pytest.raises(ValidationError):
        Mount(height_m=-1)
    with pytest.raises(ValidationError):
        Mount(height_m=1, pitch_deg=95)


def test_contact_axis_round_trip():
    a = np.array([[1.5, 4.0], [-1.5, 7.0]])
    c = contact_from_axis(a, [0.1, 0.2])
    assert np.linalg.norm(a, axis=1) - np.linalg.norm(c, axis=1) == pytest.approx([0.1, 0.2])
    assert np.allclose(axis_from_contact(c, [0.1, 0.2]), a)


def test_invert_T():
    T = T_from_Rt(rot_y(20), [1, 2, 3])
    assert np.allclose(invert_T(T) @ T, np.eye(4))


def test_detection_edges():
    d = Detection.from_edges(10, 20, 20, 40)
    assert (d.xmin, d.xmax, d.ymax) == (10, 19, 39)
    assert d.width_px == 10 and d.bottom_mid_px == (14.5, 39)
    assert d.edges() == (10, 20, 20, 40)
    clipped, changed = Detection(-5, 0, 100, 50).clipped(64, 48)
    assert changed and clipped.xmin == 0 and clipped.xmax == 63 and clipped.ymax == 47
    assert Detection(70, 0, 80, 10).is_outside(64, 48)
    with pytest.raises(ValidationError):
        Detection(float("nan"), 0, 1, 1)


def test_boards():
    seed = Board("chessboard", 7, 11, 0.040)
    assert seed.squares == (8, 12) and seed.is_symmetric_180
    assert not Board("chessboard", 9, 6, 0.025).is_symmetric_180      # 10x7 squares
    assert Board("chessboard", 8, 6, 0.025).is_symmetric_180          # 9x7 squares: odd x odd
    p = seed.object_points()
    assert p.shape == (77, 3) and p[1, 0] == pytest.approx(0.04) and p[7, 1] == pytest.approx(0.04)
    ch = Board("charuco", 10, 7, 0.04, 0.03, "5X5_100")
    assert np.allclose(ch.object_points(), ch.cv2_charuco_board().getChessboardCorners())
    assert board_from_dict(board_to_dict(ch)) == ch
    with pytest.raises(ValidationError, match="unknown key"):
        board_from_dict({**board_to_dict(seed), "colour": "red"})
    with pytest.raises(ValidationError, match="millimetres"):
        Board("chessboard", 7, 11, 40)
    with pytest.raises(ValidationError, match="markers"):
        Board("charuco", 20, 20, 0.02, 0.015, "4X4_50")


def test_json_never_nan():
    assert dumps({"a": float("nan"), "b": np.float32(1.5), "c": [np.inf]}, indent=None) == \
        '{"a": null, "b": 1.5, "c": [null]}\n'


def test_atomic_write_replaces_and_has_normal_permissions(tmp_path):
    import os
    import stat

    from stereoloc.io.atomic import atomic_path, write_text_atomic

    p = write_text_atomic(tmp_path / "a.txt", "one")
    write_text_atomic(p, "two")
    assert p.read_text() == "two"
    mask = os.umask(0)
    os.umask(mask)
    assert stat.S_IMODE(p.stat().st_mode) == 0o666 & ~mask
    with pytest.raises(RuntimeError):
        with atomic_path(tmp_path / "b.txt") as tmp:
            tmp.write_text("half")
            raise RuntimeError("crash")
    assert sorted(x.name for x in tmp_path.iterdir()) == ["a.txt"]


def test_package_reexports_every_stage_entry_point():
    import stereoloc

    for name in stereoloc._LAZY:
        assert callable(getattr(stereoloc, name)), name
    with pytest.raises(AttributeError):
        stereoloc.no_such_stage


# -- output write errors: one line naming the path, exit 2 ------------------------------------------
def test_atomic_write_below_a_file_is_one_output_error(tmp_path):
    from stereoloc.errors import OutputError
    from stereoloc.io.atomic import make_dirs, write_text_atomic

    blocker = tmp_path / "some_file"
    blocker.write_text("x")
    with pytest.raises(OutputError, match="in the way") as e:
        write_text_atomic(blocker / "out.csv", "a\n")
    assert str(blocker) in str(e.value) and "\n" not in str(e.value)
    with pytest.raises(OutputError, match="Not a directory"):
        write_text_atomic(blocker / "sub" / "out.csv", "a\n")
    with pytest.raises(OutputError, match="not a folder|in the way"):
        make_dirs(blocker)
    assert blocker.read_text() == "x"                      # nothing lost


def test_cli_maps_a_bare_os_error_to_one_line(monkeypatch, capsys):
    from stereoloc.cli import main as cli_main

    def boom(args):
        raise PermissionError(13, "Permission denied", "/no/such/out.csv")

    parser = cli_main.build_parser()
    args = parser.parse_args(["rig", "show", "x.yaml"])
    monkeypatch.setattr(cli_main, "build_parser", lambda: parser)
    monkeypatch.setattr(parser, "parse_args", lambda argv=None: (setattr(args, "_run", boom), args)[1])
    assert cli_main.main([]) == 2
    err = capsys.readouterr().err.strip()
    assert err == "stereoloc: error: /no/such/out.csv: Permission denied"


def test_deprecated_names_still_work():
    """The names renamed in 0.2.0 (CHANGELOG.md) are aliases of the new ones until 0.3.0."""
    from stereoloc import frames, navline
    from stereoloc.rig import CameraModel, Mount
    from stereoloc.sim import CameraPose, RenderedTrunk, TrunkTruth

    assert frames.T_ground_cam_from_mount is frames.T_G_cam_from_mount
    assert frames.R_ground_cam_from_mount is frames.R_G_cam_from_mount
    assert frames.mount_from_R_ground_cam is frames.mount_from_R_G_cam
    assert frames.T_alley_ground is frames.T_alley_G and frames.T2_alley_ground is frames.T2_alley_G
    assert navline.T2_alley_ground is frames.T2_alley_G
    assert TrunkTruth is RenderedTrunk
    m = Mount(1.1, 4.0, -2.0)
    assert np.array_equal(m.T_ground_cam(), m.T_G_cam())
    pose = CameraPose(1.1, 4.0, -2.0, 3.0, 0.2)
    assert np.array_equal(pose.T_ground_cam(), pose.T_G_cam())
    assert np.array_equal(pose.T_alley_ground(), pose.T_alley_G())
    cam = CameraModel([[700.0, 0.0, 319.5], [0.0, 710.0, 239.5], [0.0, 0.0, 1.0]], [0.0] * 5, (640, 480))
    assert (cam.fx, cam.fy, cam.cx, cam.cy) == (cam.fx_px, cam.fy_px, cam.cx_px, cam.cy_px) == (700, 710, 319.5, 239.5)
