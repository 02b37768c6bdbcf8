"""Pairing stereo images by name; side-by-side frames and videos."""
import numpy as np
import pytest

from stereoloc.errors import FileFormatError, ValidationError
from stereoloc.io.pairs import find_pairs, iter_sbs_video, pair_key, split_sbs


def touch(folder, *names):
    folder.mkdir(parents=True, exist_ok=True)
    for n in names:
        (folder / n).write_bytes(b"")
    return folder


@pytest.mark.parametrize("stem, key, side", [
    ("left01", "*01", "L"), ("right01", "*01", "R"), ("0_left", "0_*", "L"), ("0_Right", "0_*", "R"),
    ("img01L", "img01*", "L"), ("aloeR", "aloe*", "R"), ("L_01", "*_01", "L"), ("R01", "*01", "R"),
    ("cam_left_003", "cam_*_003", "L"), ("im0", "im*", "L"), ("im1", "im*", "R"),
    ("Lake", "Lake", None), ("frame_0003", "frame_0003", None),
])
def test_pair_key(stem, key, side):
    assert pair_key(stem) == (key, side)


def test_one_folder_layouts(tmp_path):
    d = touch(tmp_path / "a", "left1.png", "right1.png", "left2.png", "right2.png", "left10.png", "right10.png",
              "left3.png", "notes.txt", "other.png")
    pl = find_pairs(d)
    assert [p[0].name for p in pl.pairs] == ["left1.png", "left2.png", "left10.png"]   # natural order
    assert [p[1].name for p in pl.pairs] == ["right1.png", "right2.png", "right10.png"]
    assert pl.keys == ["1", "2", "10"] and len(pl) == 3
    assert [p.name for p in pl.unpaired] == ["left3.png", "other.png"]
    d = touch(tmp_path / "b", "0_left.jpg", "0_right.jpg", "1_left.jpg", "1_right.jpg", "imgL.png", "imgR.png")
    assert len(find_pairs(d)) == 3
    d = touch(tmp_path / "c", "L_5.png", "R_5.png", "x01L.bmp", "x01R.bmp")
    assert {(a.name, b.name) for a, b in find_pairs(d)} == {("L_5.png", "R_5.png"), ("x01L.bmp", "x01R.bmp")}
    # glob
    assert len(find_pairs(str(tmp_path / "a" / "*1*.png"))) == 2


def test_two_folders_and_subfolders(tmp_path):
    touch(tmp_path / "s" / "left", "0001.png", "0002.png", "0003.png")
    touch(tmp_path / "s" / "right", "0001.png", "0002.png")
    pl = find_pairs(tmp_path / "s" / "left", tmp_path / "s" / "right")
    assert [(a.parent.name, a.name, b.parent.name) for a, b in pl] == [("left", "0001.png", "right"),
                                                                        ("left", "0002.png", "right")]
    assert [p.name for p in pl.unpaired] == ["0003.png"]
    assert find_pairs(tmp_path / "s").pairs == pl.pairs                  # left/ and right/ sub-folders
    touch(tmp_path / "t" / "L", "left01.png")
    touch(tmp_path / "t" / "R", "right01.png")
    assert len(find_pairs(tmp_path / "t" / "L", tmp_path / "t" / "R")) == 1


def test_ambiguous_partners_are_unpaired(tmp_path):
    d = touch(tmp_path, "left01.png", "left01.jpg", "right01.png")
    pl = find_pairs(d)
    assert pl.pairs == [] and len(pl.unpaired) == 3


def test_missing_folder(tmp_path):
    with pytest.raises(FileFormatError, match="no such folder"):
        find_pairs(tmp_path / "none")


def test_real_opencv_pairs(shared_data):
    pl = find_pairs(shared_data / "opencv_stereo_chessboard")
    assert len(pl) == 13 and pl.unpaired == []
    assert pl.keys == ["01", "02", "03", "04", "05", "06", "07", "08", "09", "11", "12", "13", "14"]
    assert all(a.name.replace("left", "right") == b.name for a, b in pl)
    assert len(find_pairs(shared_data / "middlebury2014_trainingQ" / "Teddy")) == 1


def test_split_sbs():
    img = np.arange(4 * 6 * 3, dtype=np.uint8).reshape(4, 6, 3)
    left, right = split_sbs(img)
    assert left.shape == right.shape == (4, 3, 3)
    assert np.array_equal(np.concatenate([left, right], axis=1), img) and left.flags.c_contiguous
    assert split_sbs(np.zeros((2, 4)))[0].shape == (2, 2)
    with pytest.raises(ValidationError, match="even width"):
        split_sbs(np.zeros((4, 5)))
    with pytest.raises(ValidationError, match="expected"):
        split_sbs(np.zeros(5))


def test_iter_sbs_video(tmp_path):
    import cv2

    p = tmp_path / "sbs.avi"
    vw = cv2.VideoWriter(str(p), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (64, 24))
    if not vw.isOpened():
        pytest.skip("no video encoder in this OpenCV build")
    for i in range(5):
        f = np.zeros((24, 64, 3), np.uint8)
        f[:, :32] = 40 * i
        f[:, 32:] = 200
        vw.write(f)
    vw.release()
    frames = list(iter_sbs_video(p, step=2))
    assert [f[0] for f in frames] == [0, 2, 4]
    assert frames[1][1] == pytest.approx(0.2)
    assert frames[2][2].shape == (24, 32, 3)
    assert abs(float(frames[2][2].mean()) - 160) < 4 and abs(float(frames[2][3].mean()) - 200) < 4
    assert len(list(iter_sbs_video(p, max_frames=2))) == 2
    with pytest.raises(ValidationError):
        list(iter_sbs_video(p, step=0))
    with pytest.raises(FileFormatError, match="no such file"):
        list(iter_sbs_video(tmp_path / "none.avi"))
    (tmp_path / "bad.avi").write_bytes(b"not a video at all")
    with pytest.raises(FileFormatError):
        list(iter_sbs_video(tmp_path / "bad.avi"))


def test_iter_sbs_video_odd_width(tmp_path, monkeypatch):
    import cv2

    class FakeCapture:
        def __init__(self, path):
            pass

        def isOpened(self):
            return True

        def get(self, prop):
            return 25.0

        def read(self):
            return True, np.zeros((4, 7, 3), np.uint8)

        def release(self):
            pass

    p = tmp_path / "odd.avi"
    p.write_bytes(b"x")
    monkeypatch.setattr(cv2, "VideoCapture", FakeCapture)
    with pytest.raises(FileFormatError, match="even width") as e:
        list(iter_sbs_video(p))
    assert e.value.field == "frame 0" and e.value.source == str(p)


def test_iter_sbs_video_without_frames(tmp_path, monkeypatch):
    import cv2

    class Empty:
        def __init__(self, path):
            pass

        def isOpened(self):
            return True

        def get(self, prop):
            return 0.0

        def read(self):
            return False, None

        def release(self):
            pass

    p = tmp_path / "e.avi"
    p.write_bytes(b"x")
    monkeypatch.setattr(cv2, "VideoCapture", Empty)
    with pytest.raises(FileFormatError, match="no frames"):
        list(iter_sbs_video(p))


def test_opencv_image_list(shared_data, tmp_path):
    pl = find_pairs(shared_data / "opencv_stereo_chessboard" / "stereo_calib.xml")
    assert len(pl) == 13 and pl.keys[0] == "01" and pl.pairs[-1][1].name == "right14.jpg"
    assert pl.pairs == find_pairs(shared_data / "opencv_stereo_chessboard").pairs
    # a listed file that is missing: the rest is paired, the partner reported
    touch(tmp_path, "a_left.png", "a_right.png", "b_left.png")
    (tmp_path / "list.xml").write_text('<?xml version="1.0"?>\n<opencv_storage>\n<imagelist>\n"a_left.png"\n'
                                       '"a_right.png"\n"b_left.png"\n"b_right.png"\n</imagelist>\n</opencv_storage>\n')
    pl = find_pairs(tmp_path / "list.xml")
    assert len(pl) == 1 and [p.name for p in pl.unpaired] == ["b_left.png"]
    assert [p.name for p in pl.missing] == ["b_right.png"]
    (tmp_path / "odd.xml").write_text('<?xml version="1.0"?>\n<opencv_storage>\n<imagelist>\n"a_left.png"\n'
                                      '</imagelist>\n</opencv_storage>\n')
    with pytest.raises(FileFormatError, match="odd"):
        find_pairs(tmp_path / "odd.xml")
    (tmp_path / "none.yml").write_text("foo: 1\n")
    with pytest.raises(FileFormatError, match="not an OpenCV image list"):
        find_pairs(tmp_path / "none.yml")


def test_unreadable_video_is_one_line(tmp_path):
    """FFmpeg's own complaint about a broken file is not printed beside ours (a fresh process:
    FFmpeg reads its log level when the process's first capture opens)."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    bad = tmp_path / "drive.mp4"
    bad.write_bytes(b"not a video at all")
    rig = Path(__file__).resolve().parents[1] / "calib" / "rigs" / "example_1280x720.yaml"
    r = subprocess.run([sys.executable, "-m", "stereoloc", "locate", "--rig", str(rig), "--sbs", str(bad),
                        "-o", str(tmp_path / "t.csv"), "--no-progress"], capture_output=True, text=True,
                       timeout=120, env={k: v for k, v in os.environ.items() if k != "OPENCV_FFMPEG_LOGLEVEL"})
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [f"stereoloc: error: {bad}: not a readable video"]
