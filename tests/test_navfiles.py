"""stereoloc.io.navfiles: trunk tables, hand-marked points and poses for ``navline``."""
from __future__ import annotations

import math

import numpy as np
import pytest

from stereoloc import navline as nl
from stereoloc.errors import FileFormatError
from stereoloc.io import navfiles


def test_readers_raise_naming_file_and_field(tmp_path):
    cases = {
        "bad.json": ("{not json", navfiles.read_trunk_points, None),
        "list.json": ('{"trunks": 3}', navfiles.read_trunk_points, "trunks"),
        "m_empty.csv": ("", navfiles.read_marked_points, None),
        "m_nocol.csv": ("row,u_px\nleft,1\n", navfiles.read_marked_points, "v_px"),
        "p_empty.csv": ("", navfiles.read_poses, None),
        "p_nocol.csv": ("frame,yaw_deg\n0,1\n", navfiles.read_poses, "offset_m"),
        "p_nan.csv": ("frame,yaw_deg,offset_m\n0,,1\n", navfiles.read_poses, "line 2"),
        "p_bad.csv": ("frame,yaw_deg,offset_m\n0,x,1\n", navfiles.read_poses, "line 2: yaw_deg"),
        "p_rec.json": ('[{"frame": 0, "yaw_deg": 1, "offset_m": 0}, {"frame": 1, "offset_m": 0}]',
                       navfiles.read_poses, "yaw_deg"),
    }
    for name, (text, reader, field) in cases.items():
        (tmp_path / name).write_text(text)
        with pytest.raises(FileFormatError) as e:
            reader(tmp_path / name)
        assert e.value.source == str(tmp_path / name) and e.value.field == field, name
    with pytest.raises(FileFormatError):
        navfiles.read_poses(tmp_path / "none.csv")


def test_poses_match_images_by_name_stem_or_number(tmp_path):
    (tmp_path / "p.csv").write_text("frame,yaw_deg,offset_m,forward_m,image\n"
                                    "0,1,0.1,0,\n"
                                    "run_b,2,0.2,1,\n"
                                    "9,3,0.3,2,cam/x.png\n")
    poses = navfiles.read_poses(tmp_path / "p.csv")
    assert poses.order_of("seq/left_0000.png") == 0
    assert poses.order_of("seq/frames/0009/left.png") == 2
    assert poses.order_of("run_b.png") == 1
    assert poses.order_of("x.png") == 2 and poses.order_of("cam/x.png") == 2
    assert poses.order_of("other.png") == -1 and poses.T2_for("other.png") is None
    np.testing.assert_allclose(poses.T2_for("run_b.png"), nl.T2_alley_G(2, 0.2, 1))


def test_trunk_table_mixed_axis_and_contact(tmp_path):
    (tmp_path / "t.csv").write_text("# comment line\nimage,axis_x_m,axis_z_m,x_m,z_m,status\n"
                                    "a,1,5,0.9,4.9,ok\na,,,2,6,ok\nb,,,,,ok\n")
    table = navfiles.read_trunk_points(tmp_path / "t.csv")
    groups = table.by_image()
    assert [g.image for g in groups] == ["a", "b"] and groups[0].kind == "mixed"
    np.testing.assert_allclose(groups[0].xz_m, [[1, 5], [2, 6]])
    assert groups[1].kind == "contact" and np.all(np.isnan(groups[1].xz_m))
    assert math.isnan(groups[0].uv_px[0, 0]) and list(groups[0].det_id) == [0, 1]
