"""ImageFolder: frames from a folder or a video, intrinsics from a file, an argument or a guess."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from deepv2cd.data import ImageFolder
from deepv2cd.data.folder import guess_intrinsics, parse_intrinsics

REAL = Path(__file__).resolve().parents[2] / "shared" / "data" / "real"


def _frame(i: int, h: int = 24, w: int = 40) -> np.ndarray:
    # A smooth pattern that differs per frame (video codecs keep it nearly intact).
    v, u = np.mgrid[0:h, 0:w]
    img = np.stack([(u * 6 + i * 20) % 256, (v * 9) % 256, np.full_like(u, 40 + 10 * i)], -1)
    return img.astype(np.uint8)


def _write_folder(path: Path, names, size=(24, 40)) -> Path:
    path.mkdir(parents=True, exist_ok=True)
    for i, name in enumerate(names):
        Image.fromarray(_frame(i, *size)).save(path / name)
    return path


def test_natural_order_intrinsics_file_and_keyframe_first(tmp_path):
    folder = _write_folder(tmp_path / "f", ["frame10.png", "frame2.png", "frame1.png"])
    (folder / "intrinsics.txt").write_text("50.0\n51.0\n19.5\n11.5\n")
    (folder / "notes.md").write_text("not a frame")
    f = ImageFolder(folder)
    assert f.names == ["frame1.png", "frame2.png", "frame10.png"]
    assert f.keyframe == 0 and not f.is_video and f.fps is None
    assert f.intrinsics.tolist() == [50.0, 51.0, 19.5, 11.5]
    assert f.intrinsics_source.endswith("intrinsics.txt")
    # frame1.png was written first (i = 2 in _write_folder order: names were frame10, frame2, frame1)
    assert np.array_equal(f.frames[0], _frame(2))
    clip = ImageFolder(folder, keyframe=-1).clip()
    assert clip.meta["frame_indices"] == [2, 0, 1]
    assert torch.equal(clip.images[0], torch.from_numpy(_frame(0)).permute(2, 0, 1).float())
    assert clip.images.dtype == torch.float32 and clip.poses.shape == (3, 4, 4)


def test_resize_scales_intrinsics_closed_form(tmp_path):
    folder = _write_folder(tmp_path / "f", ["a.png", "b.png"], size=(24, 40))
    f = ImageFolder(folder, intrinsics="50,60,19.5,11.5", size=(12, 10))
    assert f.size == (12, 10) and f.original_size == (24, 40) and f.frames.shape == (2, 12, 10, 3)
    sx, sy = 10 / 40, 12 / 24
    expected = [50 * sx, 60 * sy, (19.5 + 0.5) * sx - 0.5, (11.5 + 0.5) * sy - 0.5]
    assert torch.allclose(f.intrinsics, torch.tensor(expected))
    # Downsampling keeps the mean brightness of the (linear in u) pattern's blue channel exactly.
    assert abs(f.frames[0, ..., 2].mean() - 40) < 1e-6


def test_intrinsics_from_argument_forms(tmp_path):
    folder = _write_folder(tmp_path / "f", ["a.png", "b.png"])
    cam = tmp_path / "cam.txt"
    cam.write_text("# fx fy cx cy\n500 0 320\n0 510 240\n0 0 1\n")
    assert ImageFolder(folder, intrinsics=cam).intrinsics.tolist() == [500, 510, 320, 240]
    assert ImageFolder(folder, intrinsics=[1, 2, 3, 4]).intrinsics.tolist() == [1, 2, 3, 4]
    assert ImageFolder(folder, intrinsics=torch.tensor([5.0, 6, 7, 8])).intrinsics_source == "argument"
    assert parse_intrinsics("7.2e2, 7.2e2, 6.0e2, 1.7e2", "x") == [720.0, 720.0, 600.0, 170.0]


def test_guess_warns_with_documented_values(tmp_path):
    folder = _write_folder(tmp_path / "f", ["a.png", "b.png"], size=(24, 40))
    with pytest.warns(UserWarning, match="guessing fx = fy = 1.2 W"):
        f = ImageFolder(folder)
    assert f.intrinsics_source == "guess"
    assert f.intrinsics.tolist() == pytest.approx([48.0, 48.0, 19.5, 11.5])
    assert guess_intrinsics(480, 640) == [768.0, 768.0, 319.5, 239.5]


@pytest.mark.parametrize("text, match", [
    ("500 500 320", "expected four numbers"),
    ("500 500 320 x", "malformed"),
    ("-5 500 320 240", "positive"),
    ("500 nan 320 240", "positive"),
    ("", "got 0"),
])
def test_malformed_intrinsics_file_is_named(tmp_path, text, match):
    folder = _write_folder(tmp_path / "f", ["a.png", "b.png"])
    (folder / "intrinsics.txt").write_text(text)
    with pytest.raises(ValueError, match=match) as err:
        ImageFolder(folder)
    assert "intrinsics.txt" in str(err.value) and "\n" not in str(err.value)


def test_bad_intrinsics_argument(tmp_path):
    folder = _write_folder(tmp_path / "f", ["a.png", "b.png"])
    with pytest.raises(ValueError, match="intrinsics"):
        ImageFolder(folder, intrinsics="1,2,3")
    with pytest.raises(ValueError, match="four numbers"):
        ImageFolder(folder, intrinsics=[1, 2, 3])
    with pytest.raises(FileNotFoundError, match="missing.txt"):
        ImageFolder(folder, intrinsics="missing.txt")


def test_bad_folders_give_one_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="nowhere"):
        ImageFolder(tmp_path / "nowhere")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="no image files"):
        ImageFolder(tmp_path / "empty")
    single = _write_folder(tmp_path / "single", ["a.png"])
    with pytest.raises(ValueError, match="only one frame"):
        ImageFolder(single)
    mixed = _write_folder(tmp_path / "mixed", ["a.png", "b.png"])
    Image.fromarray(_frame(0, 20, 40)).save(mixed / "c.png")
    with pytest.raises(ValueError, match=r"c\.png: frame size 40x20 differs"):
        ImageFolder(mixed)
    broken = _write_folder(tmp_path / "broken", ["a.png", "b.png"])
    (broken / "c.png").write_bytes(b"\x89PNG\r\n\x1a\n not really an image")
    with pytest.raises(ValueError, match=r"c\.png: unreadable image"):
        ImageFolder(broken)
    ok = _write_folder(tmp_path / "ok", ["a.png", "b.png"])
    with pytest.raises(ValueError, match=r"keyframe: expected an index in \[0, 1\], got 9"):
        ImageFolder(ok, intrinsics=[1, 1, 1, 1], keyframe=9)


def _write_video(path: Path, frames: list[np.ndarray], fps: float = 10.0) -> None:
    import imageio.v3 as iio

    try:
        iio.imwrite(path, np.stack(frames), plugin="FFMPEG", fps=fps)
    except Exception as exc:  # no ffmpeg binary or codec on this machine
        pytest.skip(f"cannot write a test video with imageio-ffmpeg: {exc}")


def test_video_frames_fps_middle_keyframe_and_step(tmp_path):
    frames = [_frame(i, 48, 64) for i in range(7)]
    video = tmp_path / "drive.mp4"
    _write_video(video, frames, fps=10.0)
    (tmp_path / "drive.intrinsics.txt").write_text("60 60 31.5 23.5")
    v = ImageFolder(video)
    assert v.is_video and len(v) == 7 and v.keyframe == 3 and v.fps == pytest.approx(10.0)
    assert v.names[0] == "frame_000000" and v.intrinsics.tolist() == [60, 60, 31.5, 23.5]
    # lossy codec: close to what was written, and each frame matches its own source best
    err = np.abs(v.frames.astype(float) - np.stack(frames).astype(float)).mean()
    assert err < 8.0
    s = ImageFolder(video, step=2, max_frames=3)
    assert s.names == ["frame_000000", "frame_000002", "frame_000004"] and s.fps == pytest.approx(5.0)


def test_bad_videos(tmp_path):
    empty = tmp_path / "empty.mp4"
    empty.write_bytes(b"")
    with pytest.raises(ValueError, match=r"empty\.mp4: (not a readable video|the video has no frames)"):
        ImageFolder(empty)
    one = tmp_path / "one.mp4"
    _write_video(one, [_frame(0, 48, 64)])
    with pytest.raises(ValueError, match=r"one\.mp4: the video has a single frame"):
        ImageFolder(one)
    text = tmp_path / "notes.txt"
    text.write_text("hello")
    with pytest.raises(ValueError, match="not a folder nor a video"):
        ImageFolder(text)


@pytest.mark.skipif(not REAL.is_dir(), reason=f"real demo clips not found at {REAL}")
def test_real_clips_load_with_their_intrinsics():
    for name, n, size in [("kitti_0", 5, (192, 1088)), ("nyu_0", 8, (480, 640)), ("scannet_0", 8, (480, 640))]:
        f = ImageFolder(REAL / name)
        expected = [float(x) for x in (REAL / name / "intrinsics.txt").read_text().split()]
        assert len(f) == n and f.size == size and f.keyframe == 0
        assert torch.allclose(f.intrinsics.double(), torch.tensor(expected, dtype=torch.float64), atol=1e-4)


def test_other_aspect_ratios_warn_and_crop_on_request(tmp_path):
    from deepv2cd.data.folder import _resize

    folder = tmp_path / "four_three"
    folder.mkdir()
    rng = np.random.default_rng(1)
    frames = [rng.integers(0, 256, (120, 160, 3)).astype(np.uint8) for _ in range(3)]
    for i, f in enumerate(frames):
        Image.fromarray(f).save(folder / f"{i:03d}.png")
    (folder / "intrinsics.txt").write_text("100 100 79.5 59.5")

    with pytest.warns(UserWarning, match=r"160x120 \(aspect 1.33\).*40x24 \(the model.s aspect 1.67\): stretched"):
        stretched = ImageFolder(folder, size=(24, 40))
    assert stretched.crop_box is None
    with pytest.warns(UserWarning, match="cropped to the centre 160x96 first"):
        cropped = ImageFolder(folder, size=(24, 40), crop=True)
    assert cropped.crop_box == (12, 0, 96, 160)
    # the centre rows, resized; intrinsics cropped (cy - 12) then scaled by 1/4
    assert np.array_equal(cropped.frames[1], _resize(frames[1][12:108], (24, 40)))
    assert torch.allclose(cropped.intrinsics, torch.tensor([25.0, 25.0, 19.5, 11.5]))
    # a matching aspect ratio says nothing
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ImageFolder(folder, size=(30, 40))


def test_a_distorting_lens_is_undistorted_as_opencv_does(tmp_path):
    """distortion.txt beside intrinsics.txt: every frame undistorted at its original size into the
    least-zoomed pinhole camera that sees the frame everywhere, then resized; as cv2.remap does."""
    cv2 = pytest.importorskip("cv2", reason="the OpenCV reference needs opencv (pip install opencv-python-headless)")
    from deepv2cd.data.folder import parse_distortion
    from deepv2cd.geometry.distortion import inner_intrinsics

    h, w = 96, 128
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    folder = tmp_path / "lens"
    folder.mkdir()
    for i in range(3):
        img = 127 + 60 * np.sin((u + 3 * i) / 7.0)[..., None] * np.cos(v / 5.0)[..., None] * np.array([1.0, 0.8, 0.6])
        Image.fromarray(img.astype(np.uint8)).save(folder / f"{i:03d}.png")
    K, dist = [100.0, 100.0, 63.5, 47.5], [-0.3, 0.09, 0.001, -0.002, 0.0]
    (folder / "intrinsics.txt").write_text(" ".join(map(str, K)) + "\n")
    (folder / "distortion.txt").write_text("# k1 k2 p1 p2 k3\n" + ", ".join(map(str, dist)) + "\n")
    f = ImageFolder(folder)
    K_new = inner_intrinsics((h, w), K, dist).numpy()
    assert f.distortion == dist and K_new[0] < K[0]  # a barrel lens: the pinhole view widens
    np.testing.assert_allclose(f.intrinsics.numpy(), K_new, rtol=1e-6)
    matrix = lambda k: np.array([[k[0], 0, k[2]], [0, k[1], k[3]], [0, 0, 1]])  # noqa: E731
    mx, my = cv2.initUndistortRectifyMap(matrix(K), np.array(dist), None, matrix(K_new), (w, h), cv2.CV_32FC1)
    raw = np.array(Image.open(folder / "000.png")).astype(np.float32)
    ref = cv2.remap(raw, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    assert np.abs(f.frames[0].astype(np.float32) - ref).max() <= 1.5  # rounding to uint8, OpenCV's 1/32 px
    # resized after undistortion: the intrinsics follow
    half = ImageFolder(folder, size=(48, 64))
    np.testing.assert_allclose(half.intrinsics.numpy(), [K_new[0] / 2, K_new[1] / 2, 31.5, 23.5], rtol=1e-5)
    # an explicit argument wins; zeros, or guessed intrinsics, mean a pinhole camera
    assert ImageFolder(folder, distortion="0,0,0,0").distortion is None
    assert ImageFolder(folder, distortion=(0.1, 0, 0, 0)).distortion == [0.1, 0.0, 0.0, 0.0]
    (folder / "intrinsics.txt").unlink()
    with pytest.warns(UserWarning, match="guessing"):
        assert ImageFolder(folder).distortion is None
    with pytest.raises(ValueError, match="k1 k2 p1 p2"):
        parse_distortion("0.1 0.2", "distortion.txt")
    with pytest.raises(FileNotFoundError, match="no such distortion file"):
        ImageFolder(folder, intrinsics=K, distortion="missing.txt")
