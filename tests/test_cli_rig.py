"""`stereoloc rig show|import|export|scale`, the shipped seed rig, and one-line errors with exit 2."""
import numpy as np
import pytest

from stereoloc.io.rig import load_rig, save_rig, write_ros_rig

from test_rigfiles import make_rig, matlab_struct, write_like_stereo_calib


def one_line_error(code, out, err, *needles):
    assert code == 2, err
    lines = [ln for ln in err.strip().splitlines() if not ln.startswith("stereoloc: warning")]
    assert len(lines) == 1 and lines[0].startswith("stereoloc: error: "), err
    assert "Traceback" not in err
    for n in needles:
        assert n in lines[0], (n, lines[0])


def test_seed_rig_from_table2(repo_root):
    rig = load_rig(repo_root / "calib/rigs/seed_table2_1280x720.yaml")
    assert rig.baseline_m == pytest.approx(0.129, abs=0.0005)       # |T| = 129.08 mm in Table 2
    assert str(rig.image_size) == "1280x720"
    assert (rig.left.cx_px, rig.left.cy_px) == pytest.approx((649.1896, 362.9331))   # 1-based -> 0-based
    assert rig.left.fx_px == pytest.approx(925.1938)
    # OpenCV's R is MATLAB's printed RotationOfCamera2 transposed (re-orthonormalised)
    printed = np.array([[0.9998, -0.0045, -0.0200], [0.0045, 1.0000, 0.0013], [0.0200, -0.0014, 0.9998]])
    assert np.abs(rig.R_right_left - printed.T).max() < 5e-5
    assert np.abs(rig.R_right_left.T @ rig.R_right_left - np.eye(3)).max() < 1e-12
    assert rig.t_right_left_m * 1000 == pytest.approx([-129.0403, -0.3687, 3.1518])
    assert "re-orthonormalised" in (repo_root / "calib/rigs/seed_table2_1280x720.yaml").read_text()


def test_show(cli, repo_root):
    code, out, err = cli("rig", "show", repo_root / "calib/rigs/seed_table2_1280x720.yaml")
    assert code == 0, err
    for s in ("1280x720", "fx 925.194 px", "cx 649.190 px", "baseline        129.079 mm", "deg between",
              "plumb_bob", "height 1.000 m", "at 5 m 23.9 px"):
        assert s in out, s


def test_import_each_format_and_export(cli, tmp_path):
    rig = make_rig()
    pi, pe = write_like_stereo_calib(tmp_path / "cv", rig, T_scale=1000.0)
    code, out, err = cli("rig", "import", "--opencv", pi, pe, "--image-size", "1280x720", "--translation-unit", "mm",
                         "--height-m", "1.1", "--pitch-deg", "3", "-o", tmp_path / "a.yaml")
    assert code == 0 and "wrote" in out and "warning" not in err, err
    a = load_rig(tmp_path / "a.yaml")
    assert np.allclose(a.T_right_left, rig.T_right_left, atol=1e-15) and a.mount.pitch_deg == 3
    # without the unit: the baseline is 129 m -> a warning, still written
    code, out, err = cli("rig", "import", "--opencv", pi, pe, "-o", tmp_path / "w.yaml")
    assert code == 0 and "stereoloc: warning:" in err and "outside 2 cm - 1 m" in err
    write_ros_rig(rig, tmp_path / "ros")
    code, out, err = cli("rig", "import", "--ros", tmp_path / "ros/left.yaml", tmp_path / "ros/right.yaml", "-o", tmp_path / "b.yaml")
    assert code == 0, err
    import scipy.io

    scipy.io.savemat(str(tmp_path / "p.mat"), {"s": matlab_struct(rig)})
    assert cli("rig", "import", "--matlab", tmp_path / "p.mat", "-o", tmp_path / "c.yaml")[0] == 0
    assert np.allclose(load_rig(tmp_path / "c.yaml").T_right_left, rig.T_right_left, atol=1e-12)
    code, out, err = cli("rig", "export", tmp_path / "c.yaml", "--to", "kalibr", tmp_path / "kb")
    assert code == 2 and "radtan" in err               # k3 != 0 cannot go to Kalibr
    for to, names in (("opencv", ["intrinsics.yml", "extrinsics.yml"]), ("ros", ["left.yaml", "right.yaml"])):
        code, out, err = cli("rig", "export", tmp_path / "c.yaml", "--to", to, tmp_path / to)
        assert code == 0, err
        assert all((tmp_path / to / n).is_file() for n in names) and all(n in out for n in names)
    # RIG arguments accept importable folders directly
    code, out, err = cli("rig", "show", tmp_path / "ros")
    assert code == 0 and "baseline" in out
    code, out, err = cli("rig", "import", "--any", tmp_path / "opencv", "-o", tmp_path / "d.yaml")
    assert code == 0 and load_rig(tmp_path / "d.yaml") == load_rig(tmp_path / "c.yaml")
    code, out, err = cli("rig import --rectified --focal-px 700 --cx 640 --cx-right 650 --cy 360 --baseline-m 0.12 "
                         f"--image-size 1280x720 -o {tmp_path / 'z.yaml'}")
    assert code == 0 and load_rig(tmp_path / "z.yaml").right.cx_px == 650


def test_rectified_old_flag_spellings_still_work(cli, tmp_path):
    """--cx / --cx-right / --cy (before 0.2.0) are aliases of --cx-px / --cx-right-px / --cy-px."""
    rigs = []
    for cx, cxr, cy in (("--cx", "--cx-right", "--cy"), ("--cx-px", "--cx-right-px", "--cy-px")):
        out = tmp_path / f"{cx}.yaml"
        code, _, err = cli("rig", "import", "--rectified", "--focal-px", "700", cx, "640", cxr, "650", cy, "350",
                           "--baseline-m", "0.12", "--image-size", "1280x720", "-o", out)
        assert code == 0, err
        rigs.append(load_rig(out))
    assert rigs[0] == rigs[1]
    assert (rigs[1].left.cx_px, rigs[1].right.cx_px, rigs[1].left.cy_px) == (640, 650, 350)
    code, out, _ = cli("rig", "import", "--help")
    assert code == 0 and "old spelling --cx still works" in " ".join(out.split())


def test_middlebury_import(cli, shared_data, tmp_path):
    code, out, err = cli("rig", "import", "--middlebury", shared_data / "middlebury2014_trainingQ/Motorcycle/calib.txt",
                         "-o", tmp_path / "m.yaml")
    assert code == 0 and "193.00 mm" in out


def test_scale(cli, tmp_path):
    save_rig(make_rig(), tmp_path / "r.yaml")
    code, out, err = cli("rig", "scale", tmp_path / "r.yaml", "--image-size", "640x360", "-o", tmp_path / "s.yaml")
    assert code == 0, err
    s = load_rig(tmp_path / "s.yaml")
    assert str(s.image_size) == "640x360" and s.left.fx_px == pytest.approx(1050.2 / 2)
    assert s.left.cx_px == pytest.approx((641.7 + 0.5) / 2 - 0.5)
    one_line_error(*cli("rig", "scale", tmp_path / "r.yaml", "--image-size", "640x480", "-o", tmp_path / "t.yaml"),
                   "aspect ratio")
    pi, pe = write_like_stereo_calib(tmp_path / "cv", make_rig())
    one_line_error(*cli("rig", "scale", tmp_path / "cv", "--image-size", "640x360", "-o", tmp_path / "t.yaml"),
                   "--from-size")
    assert cli("rig", "scale", tmp_path / "cv", "--from-size", "1280x720", "--image-size", "640x360",
               "-o", tmp_path / "t.yaml")[0] == 0


def _rig_text(tmp_path):
    return save_rig(make_rig(), tmp_path / "good.yaml").read_text()


@pytest.mark.parametrize("case", ["missing file", "malformed YAML", "wrong matrix shape", "non-orthonormal R",
                                  "negative focal length", "unknown key", "mismatched image sizes",
                                  ".mat without the expected fields", "bad image size option",
                                  "rectified option without --rectified", "pitch without height",
                                  "image size differs from the file"])
def test_bad_input_one_line_exit_2(cli, tmp_path, case):
    good = _rig_text(tmp_path)
    bad = tmp_path / "bad.yaml"
    if case == "missing file":
        one_line_error(*cli("rig", "show", tmp_path / "none.yaml"), "none.yaml", "no such file")
    elif case == "malformed YAML":
        bad.write_text(good.replace("left:\n", "left: [\n", 1))
        one_line_error(*cli("rig", "show", bad), "bad.yaml", "malformed YAML", "line")
    elif case == "wrong matrix shape":
        bad.write_text(good.replace("  - [0.0, 0.0, 1.0]\n", "", 1))
        one_line_error(*cli("rig", "show", bad), "bad.yaml: left.K_px: expected shape (3, 3)")
    elif case == "non-orthonormal R":
        R00 = repr(float(make_rig().R_right_left[0, 0]))
        bad.write_text(good.replace(R00, "1.05", 1))
        one_line_error(*cli("rig", "show", bad), "bad.yaml: R_right_left: rotation is not orthonormal")
    elif case == "negative focal length":
        bad.write_text(good.replace("[1050.2,", "[-1050.2,", 1))
        one_line_error(*cli("rig", "export", bad, "--to", "ros", tmp_path / "o"), "bad.yaml: left.K_px:", "positive")
    elif case == "unknown key":
        bad.write_text(good + "baseline_mm: 129\n")
        one_line_error(*cli("rig", "scale", bad, "--image-size", "640x360", "-o", tmp_path / "o.yaml"),
                       "bad.yaml: baseline_mm: unknown key")
    elif case == "mismatched image sizes":
        pl, pr = write_ros_rig(make_rig(), tmp_path / "ros")
        pr.write_text(pr.read_text().replace("image_width: 1280", "image_width: 640"))
        one_line_error(*cli("rig", "import", "--ros", pl, pr, "-o", tmp_path / "o.yaml"),
                       "right.yaml: image_width:", "sizes differ")
    elif case == ".mat without the expected fields":
        import scipy.io

        scipy.io.savemat(str(tmp_path / "p.mat"), {"s": {"CameraParameters1": {"RadialDistortion": np.zeros(2)}}})
        one_line_error(*cli("rig", "import", "--matlab", tmp_path / "p.mat", "-o", tmp_path / "o.yaml"),
                       "p.mat: CameraParameters1.IntrinsicMatrix:")
        scipy.io.savemat(str(tmp_path / "q.mat"), {"x": np.eye(3)})
        one_line_error(*cli("rig", "show", tmp_path / "q.mat"), "q.mat: CameraParameters1: no stereoParameters")
    elif case == "bad image size option":
        (tmp_path / "g.yaml").write_text(good)
        one_line_error(*cli("rig", "show", tmp_path / "g.yaml", "--image-size", "1280by720"), "--image-size")
    elif case == "rectified option without --rectified":
        one_line_error(*cli("rig", "import", "--kalibr", "x.yaml", "--focal-px", "3", "-o", tmp_path / "o.yaml"),
                       "--focal-px: only with --rectified")
    elif case == "image size differs from the file":
        pl, pr = write_ros_rig(make_rig(), tmp_path / "ros")
        one_line_error(*cli("rig", "import", "--ros", pl, pr, "--image-size", "640x480", "-o", tmp_path / "o.yaml"),
                       "--image-size: the file says 1280x720")
    elif case == "pitch without height":
        (tmp_path / "g.yaml").write_text(good)
        one_line_error(*cli("rig", "import", "--any", tmp_path / "g.yaml", "--pitch-deg", "3", "-o", tmp_path / "o.yaml"),
                       "--height-m")


@pytest.mark.parametrize("argv,needle", [
    (["--focal-px", "700", "--cx-px", "640", "--cy-px", "360"], "--baseline-m: required for a rectified rig"),
    (["--cx-px", "640", "--cy-px", "360", "--baseline-m", "0.1"], "--focal-px: required for a rectified rig"),
    (["--focal-px", "700", "--cx-px", "640", "--cy-px", "360", "--baseline-m", "-0.1"], "--baseline-m: must be > 0"),
    (["--focal-px", "-700", "--cx-px", "640", "--cy-px", "360", "--baseline-m", "0.1"], "--focal-px: "),
])
def test_rectified_errors_name_the_flag(cli, tmp_path, argv, needle):
    """The library names its parameter (focal_px, baseline_m); the CLI says the flag."""
    one_line_error(*cli("rig", "import", "--rectified", *argv, "-o", tmp_path / "o.yaml"), needle)


def test_export_without_image_size_says_the_flag(cli, tmp_path):
    rig = make_rig()
    save_rig(rig.replace(left=rig.left.replace(image_size=None), right=rig.right.replace(image_size=None)),
             tmp_path / "r.yaml")
    one_line_error(*cli("rig", "export", tmp_path / "r.yaml", "--to", "ros", tmp_path / "o"),
                   "image_size: the rig has no image size", "(give --image-size WxH)")


def test_export_choices_are_the_library_formats():
    from stereoloc.cli import rig as cli_rig
    from stereoloc.io.rig import EXPORT_FORMATS

    assert cli_rig.EXPORT_FORMATS == EXPORT_FORMATS


def test_help_is_instant_and_has_examples(cli):
    code, out, err = cli("rig", "--help")
    assert code == 0 and "Example" in out and "import" in out
    code, out, err = cli("rig", "import", "--help")
    assert code == 0 and "--translation-unit" in out
