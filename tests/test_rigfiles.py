"""Rig files: stereoloc YAML, OpenCV FileStorage, ROS, Kalibr, MATLAB .mat, Middlebury calib.txt."""
import warnings

import numpy as np
import pytest

from stereoloc import CalibrationQuality, CameraModel, Mount, RejectedView, StereoRig
from stereoloc.errors import FileFormatError, StereolocError, ValidationError
from stereoloc.frames import T_from_Rt, rot_x, rot_y, rot_z
from stereoloc.io.rig import (RigFileWarning, detect_rig_format, export_rig, load_rig, read_kalibr_rig,
                              read_matlab_rig, read_opencv_rig, read_ros_rig, rig_from_middlebury_calib, save_rig,
                              write_kalibr_rig, write_opencv_rig, write_ros_rig)
from stereoloc.rig import ImageSize, rig_rectified

#: ROS stores what we write at full precision; R, T come back through R1, R2, P1, P2 (a solve).
ROS_TOL = 1e-9
#: A ROS file written with 5 decimals (as some drivers do) keeps R to ~1e-5 and T to ~1e-5 m.
ROS_5DIGIT_TOL = 5e-5
#: MATLAB struct -> rig: pure arithmetic (transpose, -1, /1000).
MATLAB_TOL = 1e-12


def make_rig(**kw):
    K1 = np.array([[1050.2, 0, 641.7], [0, 1049.8, 358.9], [0, 0, 1]])
    K2 = np.array([[1046.1, 0, 633.4], [0, 1046.5, 362.2], [0, 0, 1]])
    left = CameraModel(K1, [-0.21, 0.08, 0.0011, -0.0007, -0.012], (1280, 720))
    right = CameraModel(K2, [-0.19, 0.05, -0.0004, 0.0009, 0.0], (1280, 720))
    T = T_from_Rt(rot_y(0.8) @ rot_x(-0.3) @ rot_z(0.15), [-0.1293, 0.0011, -0.0024])
    return StereoRig(left, right, T, **kw)


QUALITY = CalibrationQuality(rms_left_px=0.21, rms_right_px=0.23, rms_stereo_px=0.25, epipolar_rms_px=0.11,
                             square_size_given_m=0.04, square_size_measured_m=0.0401, views_used=27,
                             views_rejected=(RejectedView("l3.png", "r3.png", "board not found in right"),),
                             date="2026-12-14T03:00:00Z", board={"kind": "chessboard", "cols": 7, "rows": 11,
                                                                 "square_size_m": 0.04},
                             distortion_model="plumb_bob", param_std={"fx_left": 0.7, "baseline_m": 0.0002},
                             verdict="good", reasons=("rms below 0.5 px",), software="stereoloc 0.1.0")


def close(a, b, tol):
    assert np.abs(a.left.K - b.left.K).max() <= tol * 1000
    assert np.abs(a.right.K - b.right.K).max() <= tol * 1000
    for ca, cb in ((a.left, b.left), (a.right, b.right)):
        n = max(ca.dist.size, cb.dist.size)
        assert np.abs(np.pad(ca.dist, (0, n - ca.dist.size)) - np.pad(cb.dist, (0, n - cb.dist.size))).max() <= tol
    assert np.abs(a.T_right_left - b.T_right_left).max() <= tol
    assert a.image_size == b.image_size


# ----------------------------------------------------------------------------------------- YAML
def test_yaml_round_trip_is_exact(tmp_path):
    for rig in (make_rig(), make_rig(mount=Mount(1.05, 4.5, -0.7), quality=QUALITY),
                make_rig().replace(left=make_rig().left.replace(image_size=None),
                                   right=make_rig().right.replace(image_size=None))):
        p = save_rig(rig, tmp_path / "rig.yaml")
        back = load_rig(p)
        assert back == rig
        assert back.mount == rig.mount and back.quality == rig.quality
    text = p.read_text()
    assert "schema_version: 1" in text and "t_right_left_m" in text and "K_px:\n  - [" in text


def test_yaml_reads_hand_written_numbers(tmp_path):
    p = save_rig(make_rig(), tmp_path / "rig.yaml")
    text = p.read_text().replace("dist: [-0.21,", "dist: [-2.1e-1,")
    (tmp_path / "h.yaml").write_text(text)
    assert load_rig(tmp_path / "h.yaml").left.dist[0] == -0.21


def _edit(tmp_path, old, new, count=1):
    text = save_rig(make_rig(mount=Mount(1.0)), tmp_path / "rig.yaml").read_text()
    assert old in text, old
    p = tmp_path / "bad.yaml"
    p.write_text(text.replace(old, new, count))
    return p


@pytest.mark.parametrize("old, new, field, match", [
    ("schema_version: 1", "schema_version: 2", "schema_version", "unsupported"),
    ("schema_version: 1\n", "", "schema_version", "missing"),
    ("left:\n", "lefty:\n", "lefty", "unknown key"),
    ("  distortion_model: plumb_bob\n", "  distortion_model: plumb_bob\n  colour: red\n", "left.colour", "unknown key"),
    ("mount: {height_m: 1.0,", "mount: {height_mm: 1.0,", "mount.height_mm", "unknown key"),
    ("  - [0.0, 0.0, 1.0]\n", "", "left.K_px", "shape"),
    ("[1050.2, 0.0, 641.7]", "[-1050.2, 0.0, 641.7]", "left.K_px", "positive"),
    ("[1050.2, 0.0, 641.7]", "[1050.2, 0.0, abc]", "left.K_px", "numeric"),
    ("t_right_left_m: [", "t_right_left_m: [0.0, ", "t_right_left_m", "shape"),
    ("R_right_left:\n- [", "R_right_left:\n- [1.1, 0, 0]\n- [", "R_right_left", "shape"),
    ("dist: [-0.21, 0.08, 0.0011,", "dist: [", "left.dist", "coefficients"),
    ("image_size_px: [1280, 720]", "image_size_px: [1280]", "image_size_px", "width, height"),
    ("image_size_px: [1280, 720]", "image_size_px: [0, 720]", "image_size_px", "positive"),
    ("mount: {height_m: 1.0,", "mount: {height_m: -1.0,", "mount.height_m", "0, 20"),
    ("mount: {height_m: 1.0, pitch_deg: 0.0, roll_deg: 0.0}", "mount: {pitch_deg: 0.0}", "mount.height_m", "missing"),
])
def test_yaml_errors_name_file_and_field(tmp_path, old, new, field, match):
    p = _edit(tmp_path, old, new)
    with pytest.raises(StereolocError, match=match) as e:
        load_rig(p)
    assert e.value.source == str(p) and e.value.field == field, str(e.value)
    assert "\n" not in str(e.value)


def test_yaml_rotation_must_be_orthonormal(tmp_path):
    rig = make_rig()
    p = save_rig(rig, tmp_path / "rig.yaml")
    R = rig.R_right_left
    text = p.read_text().replace(repr(float(R[0, 0])), repr(float(R[0, 0]) * 1.01), 1)
    (tmp_path / "r.yaml").write_text(text)
    with pytest.raises(ValidationError, match="not orthonormal") as e:
        load_rig(tmp_path / "r.yaml")
    assert e.value.field == "R_right_left"


def test_yaml_structure_errors(tmp_path):
    cases = {"a.yaml": ("left: [1, 2\n", FileFormatError, "malformed YAML", "line 2"),
             "b.yaml": ("- 1\n- 2\n", FileFormatError, "not a stereoloc rig", None),
             "c.yaml": ("schema_version: 1\nleft: 3\n", ValidationError, "missing required", "right"),
             "d.yaml": ("schema_version: 1\nleft: 3\nright: 3\nR_right_left: 1\nt_right_left_m: 1\n",
                        ValidationError, "mapping", "left")}
    for name, (text, exc, match, field) in cases.items():
        (tmp_path / name).write_text(text)
        with pytest.raises(exc, match=match) as e:
            load_rig(tmp_path / name)
        assert e.value.source == str(tmp_path / name) and e.value.field == field
    (tmp_path / "bin.yaml").write_bytes(b"\xff\xfe\x00\x01")
    with pytest.raises(FileFormatError, match="not a text file"):
        load_rig(tmp_path / "bin.yaml")
    with pytest.raises(FileFormatError, match="no such file"):
        load_rig(tmp_path / "none.yaml")
    p = save_rig(make_rig(), tmp_path / "rig.yaml")
    text = p.read_text().replace("quality", "q")
    (tmp_path / "q.yaml").write_text(text + "quality: {views_rejected: [{left: a}]}\n")
    with pytest.raises(ValidationError, match="views_rejected") as e:
        load_rig(tmp_path / "q.yaml")
    assert e.value.field == "quality"
    (tmp_path / "v.yaml").write_text(text + "quality: {verdict: great}\n")
    with pytest.raises(ValidationError, match="good, acceptable") as e:
        load_rig(tmp_path / "v.yaml")
    assert e.value.source == str(tmp_path / "v.yaml")
    (tmp_path / "m.yaml").write_text(text + "mount: {height_m: 1.0, pitch_deg: 91}\n")
    with pytest.raises(ValidationError, match="-90, 90"):
        load_rig(tmp_path / "m.yaml")


def test_image_size_option(tmp_path):
    rig = make_rig()
    p = save_rig(rig, tmp_path / "rig.yaml")
    assert load_rig(p, image_size=(1280, 720)) == rig
    with pytest.raises(ValidationError, match="rig scale") as e:
        load_rig(p, image_size=(640, 480))
    assert e.value.field == "image_size"


# --------------------------------------------------------------------------------------- OpenCV
def write_like_stereo_calib(folder, rig, *, rational=False, T_scale=1.0, ext=".yml"):
    """Exactly what OpenCV's samples/cpp/stereo_calib.cpp writes (cv::FileStorage, M1 D1 M2 D2 and
    R T R1 R2 P1 P2 Q; D is 1xN; T a 3x1 column in square units)."""
    import cv2

    folder.mkdir(parents=True, exist_ok=True)
    D1, D2 = rig.left.dist.reshape(1, -1), rig.right.dist.reshape(1, -1)
    if rational:
        D1 = np.concatenate([D1, [[0.01, -0.002, 0.0005]]], axis=1)
        D2 = np.concatenate([D2, [[0.02, 0.001, -0.0003]]], axis=1)
    fs = cv2.FileStorage(str(folder / f"intrinsics{ext}"), cv2.FILE_STORAGE_WRITE)
    fs.write("M1", rig.left.K), fs.write("D1", D1), fs.write("M2", rig.right.K), fs.write("D2", D2)
    fs.release()
    R, T = rig.opencv_R_T()
    R1, R2, P1, P2, Q, _, _ = cv2.stereoRectify(rig.left.K, rig.left.dist, rig.right.K, rig.right.dist,
                                                (1280, 720), R, T, flags=cv2.CALIB_ZERO_DISPARITY, alpha=1)
    fs = cv2.FileStorage(str(folder / f"extrinsics{ext}"), cv2.FILE_STORAGE_WRITE)
    for k, v in (("R", R), ("T", T * T_scale), ("R1", R1), ("R2", R2), ("P1", P1), ("P2", P2), ("Q", Q)):
        fs.write(k, v)
    fs.release()
    return folder / f"intrinsics{ext}", folder / f"extrinsics{ext}"


def test_opencv_stereo_calib_files_import(tmp_path):
    rig = make_rig()
    for ext in (".yml", ".yaml", ".xml"):
        pi, pe = write_like_stereo_calib(tmp_path / ext[1:], rig, ext=ext)
        got = read_opencv_rig(pi, pe, image_size=(1280, 720))
        close(got, rig, 0.0)
        assert load_rig(tmp_path / ext[1:]).image_size is None
        assert load_rig(pi, image_size=ImageSize(1280, 720)) == got
        assert load_rig(pe, image_size=(1280, 720)) == got
    pi, pe = write_like_stereo_calib(tmp_path / "rat", rig, rational=True)
    got = read_opencv_rig(pi, pe)
    assert got.left.distortion_model == "rational_polynomial" and got.left.dist.size == 8
    # calibrated with the square size in mm: T in mm
    pi, pe = write_like_stereo_calib(tmp_path / "mm", rig, T_scale=1000.0)
    with pytest.warns(RigFileWarning, match="outside 2 cm - 1 m"):
        read_opencv_rig(pi, pe)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        got = read_opencv_rig(pi, pe, translation_unit="mm")
    assert got.baseline_m == pytest.approx(rig.baseline_m, rel=1e-12)
    with pytest.raises(ValidationError, match="m or mm"):
        read_opencv_rig(pi, pe, translation_unit="inch")


def test_opencv_real_intrinsics_file(shared_data, tmp_path):
    import cv2

    pe = tmp_path / "extrinsics.yml"
    fs = cv2.FileStorage(str(pe), cv2.FILE_STORAGE_WRITE)
    fs.write("R", np.eye(3)), fs.write("T", np.array([[-3.344], [0.042], [0.053]]) * 0.025)
    fs.release()
    rig = read_opencv_rig(shared_data / "opencv_stereo_chessboard" / "intrinsics.yml", pe, image_size=(640, 480))
    assert rig.left.fx_px == pytest.approx(534.80326845051309)
    assert (rig.left.cx_px, rig.left.cy_px, rig.right.cx_px, rig.right.cy_px) == pytest.approx(
        (335.68643204394891, 240.66183054066337, 334.55744527912015, 242.05324573376600))
    assert rig.left.dist == pytest.approx([0.29589439552724328, -1.0354662043042675, 0, 0, 0])
    assert rig.right.dist[0] == pytest.approx(-0.16916358306948096)
    assert rig.baseline_m == pytest.approx(0.0836, abs=1e-3)


def test_opencv_export_writes_rectification(tmp_path):
    import cv2

    rig = make_rig()
    pi, pe = write_opencv_rig(rig, tmp_path)
    fs = cv2.FileStorage(str(pe), cv2.FILE_STORAGE_READ)
    for k in ("R", "T", "R1", "R2", "P1", "P2", "Q"):
        assert not fs.getNode(k).empty(), k
    assert fs.getNode("T").mat().shape == (3, 1)
    assert load_rig(tmp_path) == rig       # image size kept via image_width/height
    write_opencv_rig(rig, tmp_path / "x", ext=".xml")
    assert load_rig(tmp_path / "x") == rig
    with pytest.raises(ValidationError):
        write_opencv_rig(rig, tmp_path, ext=".txt")


def test_opencv_bad_files(tmp_path):
    import cv2

    rig = make_rig()
    pi, pe = write_like_stereo_calib(tmp_path, rig)
    with pytest.raises(FileFormatError, match="no such file"):
        read_opencv_rig(tmp_path / "none.yml", pe)
    (tmp_path / "junk.yml").write_text("%YAML:1.0\nM1: [1, 2\n")
    with pytest.raises(FileFormatError, match="FileStorage") as e:
        read_opencv_rig(tmp_path / "junk.yml", pe)
    assert e.value.source == str(tmp_path / "junk.yml")

    def fs_file(name, **mats):
        fs = cv2.FileStorage(str(tmp_path / name), cv2.FILE_STORAGE_WRITE)
        for k, v in mats.items():
            fs.write(k, v)
        fs.release()
        return tmp_path / name

    K, D = rig.left.K, rig.left.dist.reshape(1, -1)
    cases = [
        (fs_file("i1.yml", M1=K, D1=D, M2=K), pe, "D2", "missing"),
        (fs_file("i2.yml", M1=K[:2], D1=D, M2=K, D2=D), pe, "M1", "shape"),
        (fs_file("i3.yml", M1=K, D1=np.zeros((2, 3)), M2=K, D2=D), pe, "D1", "vector"),
        (fs_file("i4.yml", M1=K, D1=np.zeros((1, 6)), M2=K, D2=D), pe, "D1", "no OpenCV model"),
        (fs_file("i5.yml", M1=K * np.array([[-1], [1], [1]]), D1=D, M2=K, D2=D), pe, "M1", "positive"),
        (pi, fs_file("e1.yml", R=np.eye(3) * 1.01, T=np.ones((3, 1))), "R", "not orthonormal"),
        (pi, fs_file("e2.yml", R=np.eye(3), T=np.ones((4, 1))), "T", "3 values"),
        (pi, fs_file("e3.yml", R=np.eye(3), T=np.zeros((3, 1))), "T", "baseline is zero"),
        (pi, fs_file("e4.yml", T=np.ones((3, 1))), "R", "missing"),
    ]
    for a, b, field, match in cases:
        with pytest.raises(StereolocError, match=match) as e:
            read_opencv_rig(a, b)
        assert e.value.field == field and e.value.source in (str(a), str(b)), str(e.value)
    # a Rodrigues vector instead of a matrix is understood
    pr = fs_file("e5.yml", R=cv2.Rodrigues(rig.R_right_left)[0], T=rig.opencv_R_T()[1])
    assert np.allclose(read_opencv_rig(pi, pr).R_right_left, rig.R_right_left, atol=1e-12)
    # R stored with 6 digits: re-orthonormalised with a warning
    pr = fs_file("e6.yml", R=np.round(rig.R_right_left, 4), T=rig.opencv_R_T()[1])
    with pytest.warns(RigFileWarning, match="re-orthonormalised"):
        got = read_opencv_rig(pi, pr)
    assert np.abs(got.R_right_left - rig.R_right_left).max() < 1e-4


# ------------------------------------------------------------------------------------------ ROS
def test_ros_round_trip(tmp_path):
    rig = make_rig()
    pl, pr = write_ros_rig(rig, tmp_path)
    assert (pl.name, pr.name) == ("left.yaml", "right.yaml")
    close(read_ros_rig(pl, pr), rig, ROS_TOL)
    close(load_rig(tmp_path), rig, ROS_TOL)


def test_ros_few_digits(tmp_path):
    import yaml

    rig = make_rig()
    write_ros_rig(rig, tmp_path)
    for name in ("left.yaml", "right.yaml"):
        d = yaml.safe_load((tmp_path / name).read_text())
        for k in ("rectification_matrix", "projection_matrix", "camera_matrix"):
            d[k]["data"] = [round(v, 5) for v in d[k]["data"]]
        (tmp_path / name).write_text(yaml.safe_dump(d))
    got = load_rig(tmp_path)
    assert np.abs(got.R_right_left - rig.R_right_left).max() < ROS_5DIGIT_TOL
    assert np.abs(got.t_right_left_m - rig.t_right_left_m).max() < ROS_5DIGIT_TOL


def test_ros_bad_files(tmp_path):
    import yaml

    rig = make_rig()
    pl, pr = write_ros_rig(rig, tmp_path)
    good = yaml.safe_load(pr.read_text())

    def variant(**changes):
        d = dict(good)
        d.update(changes)
        p = tmp_path / f"v{len(list(tmp_path.iterdir()))}.yaml"
        p.write_text(yaml.safe_dump(d))
        return p

    cases = [
        (variant(camera_matrix={"rows": 3, "cols": 2, "data": [1, 2, 3, 4, 5, 6]}), "camera_matrix", "9 values"),
        (variant(image_width=640, image_height=480), "image_width", "sizes differ"),
        (variant(projection_matrix={"data": [900, 0, 640, 0, 0, 900, 360, 0, 0, 0, 1, 0]}),
         "projection_matrix", "mono calibration"),
        (variant(projection_matrix={"data": [0] * 12}), "projection_matrix", "singular"),
        (variant(rectification_matrix={"data": [2, 0, 0, 0, 1, 0, 0, 0, 1]}), "rectification_matrix", "orthonormal"),
        (variant(distortion_model="weird"), "distortion_model", "unknown distortion"),
        (variant(projection_matrix={"rows": 3}), "projection_matrix.data", "missing"),
        (variant(image_width="big"), "image_width", "bad image size"),
    ]
    for p, field, match in cases:
        with pytest.raises(StereolocError, match=match) as e:
            read_ros_rig(pl, p)
        assert e.value.field == field and e.value.source == str(p), str(e.value)
    d = dict(good)
    del d["rectification_matrix"]
    (tmp_path / "n.yaml").write_text(yaml.safe_dump(d))
    with pytest.raises(FileFormatError, match="missing") as e:
        read_ros_rig(pl, tmp_path / "n.yaml")
    assert e.value.field == "rectification_matrix"
    (tmp_path / "o.yaml").write_text("foo: 1\n")
    with pytest.raises(FileFormatError, match="camera_info"):
        read_ros_rig(pl, tmp_path / "o.yaml")
    with pytest.raises(FileFormatError, match="one camera of a ROS"):
        load_rig(pl)
    with pytest.raises(ValidationError, match="no image size"):
        write_ros_rig(rig.replace(left=rig.left.replace(image_size=None), right=rig.right.replace(image_size=None)),
                      tmp_path / "x")


# --------------------------------------------------------------------------------------- Kalibr
def test_kalibr_round_trip_and_errors(tmp_path):
    rig = make_rig()
    rig = rig.replace(left=rig.left.replace(dist=rig.left.dist[:4]))
    p = write_kalibr_rig(rig, tmp_path / "camchain.yaml")
    close(read_kalibr_rig(p), rig, 0.0)
    close(load_rig(tmp_path), rig, 0.0)
    with pytest.raises(ValidationError, match="radtan") as e:
        write_kalibr_rig(make_rig(), tmp_path / "x.yaml")          # k3 = -0.012 would be lost
    assert e.value.field == "left.dist"
    skewed = rig.replace(left=rig.left.replace(K=rig.left.K + np.array([[0, 1.0, 0], [0, 0, 0], [0, 0, 0]])))
    with pytest.raises(ValidationError, match="skew"):
        write_kalibr_rig(skewed, tmp_path / "x.yaml")
    text = p.read_text()
    for old, new, field in [("camera_model: pinhole", "camera_model: omni", "cam0.camera_model"),
                            ("distortion_model: radtan", "distortion_model: fov", "cam0.distortion_model"),
                            ("  T_cn_cnm1:", "  T_xx:", "cam1.T_cn_cnm1"),
                            ("intrinsics: [1050.2, ", "intrinsics: [", "cam0.intrinsics"),
                            ("resolution: [1280, 720]\ncam1", "resolution: [640, 480]\ncam1", "cam1.resolution")]:
        (tmp_path / "k.yaml").write_text(text.replace(old, new, 1))
        with pytest.raises(StereolocError) as e:
            read_kalibr_rig(tmp_path / "k.yaml")
        assert e.value.field == field and e.value.source == str(tmp_path / "k.yaml"), str(e.value)
    (tmp_path / "k.yaml").write_text("cam0: {}\n")
    with pytest.raises(FileFormatError, match="Kalibr"):
        read_kalibr_rig(tmp_path / "k.yaml")


def test_fisheye_kalibr_and_ros(tmp_path):
    rig = make_rig()
    fe = dict(dist=[0.01, -0.004, 0.001, -0.0002], distortion_model="equidistant")
    rig = rig.replace(left=rig.left.replace(**fe), right=rig.right.replace(**fe))
    close(read_kalibr_rig(write_kalibr_rig(rig, tmp_path / "c.yaml")), rig, 0.0)
    got = read_ros_rig(*write_ros_rig(rig, tmp_path / "ros"))
    assert got.left.is_fisheye
    close(got, rig, ROS_TOL)


def test_round_trip_chain_keeps_K_D_R_T(tmp_path):
    """stereoloc YAML -> OpenCV -> ROS -> Kalibr -> stereoloc YAML."""
    rig = make_rig()
    rig = rig.replace(left=rig.left.replace(dist=rig.left.dist[:4]), right=rig.right.replace(dist=rig.right.dist[:4]))
    r = load_rig(save_rig(rig, tmp_path / "a.yaml"))
    r = load_rig(tmp_path / "cv") if export_rig(r, "opencv", tmp_path / "cv") else None
    r = load_rig(tmp_path / "ros") if export_rig(r, "ros", tmp_path / "ros") else None
    r = load_rig(tmp_path / "kb") if export_rig(r, "kalibr", tmp_path / "kb") else None
    r = load_rig(export_rig(r, "stereoloc", tmp_path / "end")[0])
    close(r, rig, ROS_TOL)
    with pytest.raises(ValidationError, match="unknown format"):
        export_rig(rig, "matlab", tmp_path)


# --------------------------------------------------------------------------------------- MATLAB
def matlab_struct(rig, *, units="millimeters", form="IntrinsicMatrix", pose=False):
    """A ``toStruct(stereoParams)`` built from ``rig`` with MATLAB's conventions."""
    s = {}
    for i, cam in ((1, rig.left), (2, rig.right)):
        Km = cam.K.copy()
        Km[0, 2] += 1
        Km[1, 2] += 1                                   # MATLAB's 1-based pixel centres
        c = {"RadialDistortion": np.array([cam.dist[0], cam.dist[1], cam.dist[4]]),
             "TangentialDistortion": np.array([cam.dist[2], cam.dist[3]]),
             "ImageSize": np.array([float(cam.image_size.height), float(cam.image_size.width)]),
             "WorldUnits": units, "EstimateSkew": False, "NumRadialDistortionCoefficients": 3.0}
        if form == "IntrinsicMatrix":
            c["IntrinsicMatrix"] = Km.T                 # row-vector convention
        else:
            c["K"] = Km
        s[f"CameraParameters{i}"] = c
    R, T = rig.opencv_R_T()
    scale = {"millimeters": 1000.0, "m": 1.0, "cm": 100.0}[units]
    if pose:
        s["PoseCamera2"] = {"R": R.T, "Translation": (-R.T @ T).reshape(3) * scale}
    else:
        s["RotationOfCamera2"] = R.T
        s["TranslationOfCamera2"] = T.reshape(1, 3) * scale
    s["WorldUnits"] = units
    return s


@pytest.mark.parametrize("form, pose, units", [("IntrinsicMatrix", False, "millimeters"), ("K", True, "m"),
                                               ("IntrinsicMatrix", True, "cm")])
def test_matlab_struct_imports_to_the_rig(tmp_path, form, pose, units):
    import scipy.io

    rig = make_rig()
    p = tmp_path / "p.mat"
    scipy.io.savemat(str(p), {"s": matlab_struct(rig, units=units, form=form, pose=pose)})
    close(read_matlab_rig(p), rig, MATLAB_TOL)
    close(load_rig(p), rig, MATLAB_TOL)
    # the PoseCamera2 4x4 form
    if pose:
        s = matlab_struct(rig, units=units, form=form, pose=True)
        A = np.eye(4)
        A[:3, :3], A[:3, 3] = s["PoseCamera2"]["R"], s["PoseCamera2"]["Translation"]
        s["PoseCamera2"] = {"A": A}
        scipy.io.savemat(str(p), {"stereoParams": s})
        close(read_matlab_rig(p), rig, MATLAB_TOL)


def test_matlab_bad_files(tmp_path):
    import scipy.io

    rig = make_rig()
    p = tmp_path / "p.mat"

    def save(s):
        scipy.io.savemat(str(p), {"s": s})
        return p

    good = matlab_struct(rig)
    cases = []
    s = dict(good)
    del s["RotationOfCamera2"]
    cases.append((s, "RotationOfCamera2", "no RotationOfCamera2"))
    s = dict(good)
    del s["TranslationOfCamera2"]
    cases.append((s, "TranslationOfCamera2", "missing"))
    s = {k: v for k, v in good.items() if k != "CameraParameters2"}
    cases.append((s, "CameraParameters2", "missing"))
    s = dict(good, WorldUnits="furlongs")
    cases.append((s, "WorldUnits", "unknown unit"))
    s = dict(good, RotationOfCamera2=np.eye(3) * 1.1)
    cases.append((s, "RotationOfCamera2", "not orthonormal"))
    c1 = {k: v for k, v in good["CameraParameters1"].items() if k != "IntrinsicMatrix"}
    cases.append((dict(good, CameraParameters1=c1), "CameraParameters1.IntrinsicMatrix", "no IntrinsicMatrix"))
    c1 = dict(good["CameraParameters1"], RadialDistortion=np.zeros(4))
    cases.append((dict(good, CameraParameters1=c1), "CameraParameters1.RadialDistortion", "2 or 3"))
    c1 = dict(good["CameraParameters1"], TangentialDistortion=np.zeros(3))
    cases.append((dict(good, CameraParameters1=c1), "CameraParameters1.TangentialDistortion", "2 coefficients"))
    c2 = dict(good["CameraParameters2"], ImageSize=np.array([480.0, 640.0]))
    cases.append((dict(good, CameraParameters2=c2), "ImageSize", "sizes differ"))
    s = dict(good, TranslationOfCamera2=np.zeros(2))
    cases.append((s, "TranslationOfCamera2", "3 values"))
    s = {k: v for k, v in good.items() if k not in ("RotationOfCamera2", "TranslationOfCamera2")}
    s["PoseCamera2"] = {"R": np.eye(3)}
    cases.append((s, "PoseCamera2", "Translation"))
    for s, field, match in cases:
        with pytest.raises(StereolocError, match=match) as e:
            read_matlab_rig(save(s))
        assert e.value.field == field and e.value.source == str(p), (field, str(e.value))
    scipy.io.savemat(str(p), {"x": np.eye(3)})
    with pytest.raises(FileFormatError, match="no stereoParameters struct") as e:
        read_matlab_rig(p)
    (tmp_path / "junk.mat").write_bytes(b"MATLAB 5.0 MAT-file but not really" * 3)
    with pytest.raises(FileFormatError, match="readable MATLAB"):
        read_matlab_rig(tmp_path / "junk.mat")
    with pytest.raises(FileFormatError, match="no variable"):
        read_matlab_rig(save(good), variable="t")
    with pytest.raises(FileFormatError, match="no such file"):
        read_matlab_rig(tmp_path / "none.mat")
    s = {k: v for k, v in good.items() if k != "WorldUnits"}
    s["CameraParameters1"] = {k: v for k, v in good["CameraParameters1"].items() if k != "WorldUnits"}
    s["CameraParameters2"] = s["CameraParameters1"]
    with pytest.warns(RigFileWarning, match="assuming millimetres"):
        read_matlab_rig(save(s))


# ----------------------------------------------------------------------------------- Middlebury
MIDDLEBURY = {  # scene: (W, H, f, cx0, cy0, cx1, baseline_mm), from the data README's table
    "Motorcycle": (741, 497, 999.421, 294.182, 252.932, 326.96, 193.001),
    "Adirondack": (718, 496, 1038.018, 322.037, 243.393, 375.308, 176.252),
    "Pipes": (735, 485, 989.886, 392.942, 243.221, 412.274, 236.922),
    "Teddy": (450, 375, 1500, 199, 187, 251, 80),
    "ArtL": (347, 277, 935, 148, 138, 198, 160),
}


@pytest.mark.parametrize("scene", sorted(MIDDLEBURY))
def test_middlebury_calib_files(shared_data, scene):
    W, H, f, cx0, cy0, cx1, b = MIDDLEBURY[scene]
    p = shared_data / "middlebury2014_trainingQ" / scene / "calib.txt"
    rig = rig_from_middlebury_calib(p)
    assert rig.image_size == ImageSize(W, H)
    assert (rig.left.fx_px, rig.left.cx_px, rig.left.cy_px, rig.right.cx_px) == pytest.approx((f, cx0, cy0, cx1))
    assert rig.baseline_m == pytest.approx(b / 1000)
    assert np.array_equal(rig.R_right_left, np.eye(3)) and rig.t_right_left_m[0] < 0
    assert load_rig(p.parent).left == rig.left


def test_middlebury_irregular_and_bad(tmp_path):
    p = tmp_path / "calib.txt"
    p.write_text("cam0=[100 0 50;0 100 40;0 0 1]\n\n   cam1= [ 100 0 60 ; 0 100 40 ; 0 0 1 ]  \n"
                 " doffs= 10 \nbaseline=  120.5\n width=101\n height= 81\nisint=0\n")
    rig = rig_from_middlebury_calib(p)
    assert rig.baseline_m == pytest.approx(0.1205) and rig.right.cx_px == 60 and rig.image_size == ImageSize(101, 81)
    p.write_text("cam0=[100 0 50;0 100 40;0 0 1]\ncam1=[100 0 60;0 100 40;0 0 1]\ndoffs=3\nbaseline=100\n")
    with pytest.warns(RigFileWarning, match="doffs"):
        assert rig_from_middlebury_calib(p).image_size is None
    for text, field in [("cam0=[1 0 5;0 1 4;0 0 1]\nbaseline=1\n", "cam1"),
                        ("cam0=[1 0 5;0 1 4]\ncam1=[1 0 5;0 1 4;0 0 1]\nbaseline=1\n", "cam0"),
                        ("cam0=[1 0 x;0 1 4;0 0 1]\ncam1=[1 0 5;0 1 4;0 0 1]\nbaseline=1\n", "cam0"),
                        ("cam0=3\ncam1=[1 0 5;0 1 4;0 0 1]\nbaseline=1\n", "cam0"),
                        ("cam0=[1 0 5;0 1 4;0 0 1]\ncam1=[1 0 5;0 1 4;0 0 1]\nbaseline=abc\n", "baseline"),
                        ("cam0=[-1 0 5;0 1 4;0 0 1]\ncam1=[1 0 5;0 1 4;0 0 1]\nbaseline=1\n", "cam0"),
                        ("cam0=[1 0 5;0 1 4;0 0 1]\ncam1=[1 0 5;0 1 4;0 0 1]\nbaseline=0\n", "baseline")]:
        p.write_text(text)
        with pytest.raises(StereolocError) as e:
            rig_from_middlebury_calib(p)
        assert e.value.field == field and e.value.source == str(p), str(e.value)
    p.write_bytes(b"\xff\xfe\xfd")
    with pytest.raises(FileFormatError, match="not a text file"):
        rig_from_middlebury_calib(p)
    with pytest.raises(FileFormatError, match="no such file"):
        rig_from_middlebury_calib(tmp_path / "none.txt")


def test_rectified_rig():
    rig = rig_rectified(focal_px=700.0, cx_px=320.0, cy_px=240.0, baseline_m=0.12, cx_right_px=330.0,
                        image_size=(640, 480))
    assert rig.baseline_m == pytest.approx(0.12) and rig.right.cx_px == 330 and rig.left.cx_px == 320
    assert not rig.left.has_distortion
    with pytest.raises(ValidationError) as e:
        rig_rectified(focal_px=700.0, cx_px=320.0, cy_px=240.0, baseline_m=-0.1)
    assert e.value.field == "baseline_m"     # the library names its parameter; the CLI maps it to the flag
    with pytest.raises(ValidationError) as e:
        rig_rectified(focal_px=None, cx_px=320.0, cy_px=240.0, baseline_m=0.1)
    assert e.value.field == "focal_px"
    with pytest.raises(ValidationError) as e:
        rig_rectified(focal_px=-5.0, cx_px=320.0, cy_px=240.0, baseline_m=0.1)
    assert e.value.field == "focal_px"


# ------------------------------------------------------------------------------------ detection
def test_detect_rig_format(tmp_path):
    rig = make_rig()
    save_rig(rig, tmp_path / "a" / "rig.yaml")
    assert detect_rig_format(tmp_path / "a")[0] == "stereoloc"
    write_ros_rig(rig, tmp_path / "a")
    with pytest.raises(FileFormatError, match="ambiguous"):
        load_rig(tmp_path / "a")
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileFormatError, match="no rig found"):
        load_rig(tmp_path / "empty")
    with pytest.raises(FileFormatError, match="no such file or folder"):
        load_rig(tmp_path / "nothing")
    (tmp_path / "x.bin").write_text("x")
    with pytest.raises(FileFormatError, match="unknown rig file type"):
        load_rig(tmp_path / "x.bin")
    pi, pe = write_opencv_rig(rig, tmp_path / "cv")
    pe.unlink()
    with pytest.raises(FileFormatError, match="without extrinsics"):
        load_rig(pi)
    pi.unlink()
    pi, pe = write_opencv_rig(rig, tmp_path / "cv2")
    pi.unlink()
    with pytest.raises(FileFormatError, match="without intrinsics"):
        load_rig(pe)
    fs_only = tmp_path / "cv2" / "other.yml"
    fs_only.write_text("%YAML:1.0\nfoo: 1\n")
    with pytest.raises(FileFormatError, match="OpenCV FileStorage file, not a stereoloc rig"):
        load_rig(fs_only)
    with pytest.raises(FileFormatError, match="OpenCV FileStorage file"):       # OpenCV 5 writes %YAML 1.2
        read_kalibr_rig(tmp_path / "cv2" / "extrinsics.yml")


# ------------------------------------------------------------------ the remaining error paths
def test_more_yaml_errors(tmp_path):
    good = save_rig(make_rig(), tmp_path / "g.yaml").read_text()
    cases = [("[1050.2, 0.0, 641.7]", "[1050.2, 0.0, null]", "left.K_px", "numeric"),
             ("[1050.2, 0.0, 641.7]", "[1050.2, 0.0, .nan]", "left.K_px", "non-finite"),
             ("  K_px:\n  - [1050.2, 0.0, 641.7]\n  - [0.0, 1049.8, 358.9]\n  - [0.0, 0.0, 1.0]\n", "",
              "left.K_px", "missing"),
             ("dist: [-0.21, 0.08, 0.0011, -0.0007, -0.012]", "dist: [[-0.21, 0.08, 0.0011, -0.0007]]",
              "left.dist", "list of coefficients"),
             ("t_right_left_m: [-0.1293, 0.0011, -0.0024]", "t_right_left_m: [0, 0, 0]", "t_right_left_m",
              "baseline is zero")]
    for old, new, field, match in cases:
        assert old in good, old
        p = tmp_path / "b.yaml"
        p.write_text(good.replace(old, new, 1))
        with pytest.raises(StereolocError, match=match) as e:
            load_rig(p)
        assert e.value.field == field and e.value.source == str(p), str(e.value)
    with pytest.raises(FileFormatError, match="not a file"):
        read_kalibr_rig(tmp_path)


def test_more_opencv_errors(tmp_path, monkeypatch):
    import cv2

    rig = make_rig()
    pi, pe = write_like_stereo_calib(tmp_path, rig)

    def fs_file(name, **mats):
        fs = cv2.FileStorage(str(tmp_path / name), cv2.FILE_STORAGE_WRITE)
        for k, v in mats.items():
            fs.write(k, v)
        fs.release()
        return tmp_path / name

    T = np.ones((3, 1))
    for R, match in ((np.eye(2), r"\(3, 3\) rotation"), (np.full((3, 3), np.nan), "non-finite"),
                     (np.diag([1.0, 1, -1]), "det -1")):
        with pytest.raises(ValidationError, match=match) as e:
            read_opencv_rig(pi, fs_file("e.yml", R=R, T=T))
        assert e.value.field == "R"
    with pytest.raises(FileFormatError, match="not an OpenCV matrix") as e:
        read_opencv_rig(pi, fs_file("s.yml", R="abc", T=T))
    assert e.value.field == "R"

    class Closed:
        def __init__(self, *a):
            pass

        def isOpened(self):
            return False

    monkeypatch.setattr(cv2, "FileStorage", Closed)
    with pytest.raises(FileFormatError, match="not a readable OpenCV"):
        read_opencv_rig(pi, pe)


def test_more_kalibr_errors(tmp_path):
    rig = make_rig()
    rig = rig.replace(left=rig.left.replace(dist=rig.left.dist[:4]))
    text = write_kalibr_rig(rig, tmp_path / "camchain.yaml").read_text()
    for new_text, field, match in [("cam0: 3\ncam1: 4\n", "cam0", "mapping"),
                                   (text.replace("  intrinsics: [1050.2", "  intrinsicz: [1050.2", 1), "cam0.intrinsics",
                                    "missing"),
                                   (text.replace("intrinsics: [1050.2", "intrinsics: [-1050.2", 1), "cam0.intrinsics",
                                    "positive")]:
        (tmp_path / "k.yaml").write_text(new_text)
        with pytest.raises(StereolocError, match=match) as e:
            read_kalibr_rig(tmp_path / "k.yaml")
        assert e.value.field == field, str(e.value)


def test_more_matlab_errors(tmp_path):
    import scipy.io

    rig = make_rig()
    p = tmp_path / "p.mat"
    good = matlab_struct(rig, form="K")
    c1 = dict(good["CameraParameters1"])
    c1["K"] = c1["K"].T                                   # IntrinsicMatrix layout in the K field
    cases = [(dict(good, CameraParameters1=c1), "CameraParameters1.K", "transposed")]
    c1 = dict(good["CameraParameters1"])
    c1["K"] = c1["K"] * np.array([[-1.0], [1], [1]])
    cases.append((dict(good, CameraParameters1=c1), "CameraParameters1.K", "positive"))
    s = {k: v for k, v in matlab_struct(rig, pose=True).items()}
    s["PoseCamera2"] = dict(s["PoseCamera2"], Translation=np.zeros(2))
    cases.append((s, "PoseCamera2.Translation", "3 values"))
    for s, field, match in cases:
        scipy.io.savemat(str(p), {"s": s})
        with pytest.raises(StereolocError, match=match) as e:
            read_matlab_rig(p)
        assert e.value.field == field and e.value.source == str(p), str(e.value)
    # a struct with FocalLength / PrincipalPoint (cameraIntrinsics) and variables at the top level
    s = matlab_struct(rig)
    for i, cam in ((1, rig.left), (2, rig.right)):
        c = dict(s[f"CameraParameters{i}"])
        del c["IntrinsicMatrix"]
        c["FocalLength"] = np.array([cam.fx_px, cam.fy_px])
        c["PrincipalPoint"] = np.array([cam.cx_px + 1, cam.cy_px + 1])
        s[f"CameraParameters{i}"] = c
    scipy.io.savemat(str(p), s)
    close(read_matlab_rig(p), rig, MATLAB_TOL)
