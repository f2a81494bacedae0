"""Skybox inputs: the strip, the download's six faces (folder and zip, read in place), and bad inputs."""

from __future__ import annotations

import zipfile
from pathlib import Path

import cv2
import numpy as np
import pytest

from mapgpt_cli.errors import DataError
from mapgpt_cli.views.skybox import KIND_FACES, KIND_STRIP, KIND_ZIP, face_name, find_source, load_strip
from tests.views.helpers import GOLDEN_SCAN, GOLDEN_VP, copy_golden_inputs, golden_strip_file, run_cli


@pytest.fixture(scope="module")
def golden_strip(golden_dir: Path) -> np.ndarray:
    image = cv2.imread(str(golden_strip_file(golden_dir)), cv2.IMREAD_COLOR)
    assert image is not None and image.shape == (512, 3072, 3)
    return image


def _faces_upscaled(strip: np.ndarray) -> list[np.ndarray]:
    """The six faces at 1024 px, as in the download (nearest 2x: INTER_AREA brings back the 512 px face exactly)."""
    n = strip.shape[0]
    return [
        cv2.resize(strip[:, k * n : (k + 1) * n], (2 * n, 2 * n), interpolation=cv2.INTER_NEAREST) for k in range(6)
    ]


def _downsize_reference(strip: np.ndarray) -> np.ndarray:
    """What downsize_skybox.py would have written for these faces: the strip through a quality-95 JPEG."""
    ok, data = cv2.imencode(".jpg", strip, [cv2.IMWRITE_JPEG_QUALITY, 95])
    assert ok
    decoded = cv2.imdecode(data, cv2.IMREAD_COLOR)
    assert decoded is not None
    return decoded


def _write_faces(folder: Path, strip: np.ndarray, ext: str) -> list[bytes]:
    folder.mkdir(parents=True, exist_ok=True)
    blobs = []
    for slot, face in enumerate(_faces_upscaled(strip)):
        params = [cv2.IMWRITE_JPEG_QUALITY, 100] if ext == ".jpg" else []
        ok, data = cv2.imencode(ext, face, params)  # PNG bytes under the download's .jpg name are fine too
        assert ok
        (folder / face_name(GOLDEN_VP, slot)).write_bytes(data.tobytes())
        blobs.append(data.tobytes())
    return blobs


def test_strip_is_read_as_stored(golden_dir: Path, golden_strip: np.ndarray) -> None:
    source = find_source(golden_dir / "render" / "inputs", GOLDEN_SCAN)
    assert source.kind == KIND_STRIP
    np.testing.assert_array_equal(load_strip(source, GOLDEN_VP), golden_strip)


def test_six_png_faces_are_downsized_like_the_simulator_script(tmp_path: Path, golden_strip: np.ndarray) -> None:
    _write_faces(tmp_path / GOLDEN_SCAN / "matterport_skybox_images", golden_strip, ".png")
    source = find_source(tmp_path, GOLDEN_SCAN)
    assert source.kind == KIND_FACES
    np.testing.assert_array_equal(load_strip(source, GOLDEN_VP), _downsize_reference(golden_strip))


@pytest.mark.parametrize("layout", ["scan", "v1"])
def test_zip_is_read_in_place(tmp_path: Path, golden_strip: np.ndarray, layout: str) -> None:
    faces_dir = tmp_path / "faces" / GOLDEN_SCAN / "matterport_skybox_images"
    blobs = _write_faces(faces_dir, golden_strip, ".jpg")
    root = tmp_path / "download"
    archive = root / GOLDEN_SCAN if layout == "scan" else root / "v1" / "scans" / GOLDEN_SCAN
    archive.mkdir(parents=True)
    with zipfile.ZipFile(archive / "matterport_skybox_images.zip", "w") as zf:
        zf.writestr(f"{GOLDEN_SCAN}/matterport_skybox_images/", b"")
        for slot, data in enumerate(blobs):
            zf.writestr(f"{GOLDEN_SCAN}/matterport_skybox_images/{face_name(GOLDEN_VP, slot)}", data)
    source = find_source(root, GOLDEN_SCAN)
    assert source.kind == KIND_ZIP
    from_zip = load_strip(source, GOLDEN_VP)
    np.testing.assert_array_equal(from_zip, load_strip(find_source(tmp_path / "faces", GOLDEN_SCAN), GOLDEN_VP))
    # JPEG faces at quality 100, then the script's own quality-95 JPEG: near the lossless strip (measured 2.1 levels).
    assert np.abs(from_zip.astype(int) - golden_strip.astype(int)).mean() < 3.0
    assert not (tmp_path / "download" / GOLDEN_SCAN / "matterport_skybox_images").exists()  # nothing unpacked


def test_zip_without_the_viewpoint_names_the_member(tmp_path: Path) -> None:
    (tmp_path / GOLDEN_SCAN).mkdir()
    with zipfile.ZipFile(tmp_path / GOLDEN_SCAN / "matterport_skybox_images.zip", "w") as zf:
        zf.writestr("other.txt", b"x")
    with pytest.raises(DataError, match=f"no member {GOLDEN_VP}_skybox0_sami.jpg"):
        load_strip(find_source(tmp_path, GOLDEN_SCAN), GOLDEN_VP)


def _render_args(skybox_dir: Path, out: Path, data_dir: Path, viewpoint: str = GOLDEN_VP) -> list[str]:
    return [
        "views", "render", "--skybox-dir", str(skybox_dir), "--out", str(out), "--data-dir", str(data_dir),
        "--scans", GOLDEN_SCAN, "--viewpoints", viewpoint, "--width", "64", "--height", "48", "--jobs", "1",
    ]  # fmt: skip


def _one_error_line(code: int, err: str) -> str:
    lines = [line for line in err.splitlines() if line.startswith("error:")]
    assert code == 1 and len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def test_missing_skybox_folder_is_one_line(tmp_path: Path, data_dir: Path) -> None:
    code, _, err = run_cli(_render_args(tmp_path / "nowhere", tmp_path / "out", data_dir))
    line = _one_error_line(code, err)
    assert f"no skyboxes for scan {GOLDEN_SCAN}" in line and "--skybox-dir" in line


def test_missing_strip_names_the_file(
    tmp_path: Path,
    golden_dir: Path,
    data_dir: Path,
) -> None:
    skybox = copy_golden_inputs(golden_dir, tmp_path / "sky")
    other = "9d70475d142140da899ba96edd92d654"  # a viewpoint of the scan whose strip is not there
    code, _, err = run_cli(_render_args(skybox, tmp_path / "out", data_dir, other))
    line = _one_error_line(code, err)
    assert f"{other}_skybox_small.jpg is missing" in line


def test_truncated_jpeg_names_the_file(
    tmp_path: Path,
    golden_strip: np.ndarray,
    data_dir: Path,
) -> None:
    folder = tmp_path / "sky" / GOLDEN_SCAN / "matterport_skybox_images"
    folder.mkdir(parents=True)
    data = cv2.imencode(".jpg", golden_strip)[1].tobytes()
    (folder / f"{GOLDEN_VP}_skybox_small.jpg").write_bytes(data[: len(data) // 2])
    code, _, err = run_cli(_render_args(tmp_path / "sky", tmp_path / "out", data_dir))
    line = _one_error_line(code, err)
    assert f"{GOLDEN_VP}_skybox_small.jpg is a truncated JPEG" in line
    assert not list((tmp_path / "out").rglob("*.jpg"))


def test_garbage_image_names_the_file(tmp_path: Path) -> None:
    folder = tmp_path / GOLDEN_SCAN / "matterport_skybox_images"
    folder.mkdir(parents=True)
    (folder / f"{GOLDEN_VP}_skybox_small.jpg").write_bytes(b"not an image at all")
    with pytest.raises(DataError, match="is not a readable JPEG or PNG image"):
        load_strip(find_source(tmp_path, GOLDEN_SCAN), GOLDEN_VP)


def test_strip_of_the_wrong_shape_is_one_line(
    tmp_path: Path,
    golden_strip: np.ndarray,
    data_dir: Path,
) -> None:
    folder = tmp_path / "sky" / GOLDEN_SCAN / "matterport_skybox_images"
    folder.mkdir(parents=True)
    cv2.imwrite(str(folder / f"{GOLDEN_VP}_skybox_small.jpg"), golden_strip[:, :2560])  # five faces
    code, _, err = run_cli(_render_args(tmp_path / "sky", tmp_path / "out", data_dir))
    line = _one_error_line(code, err)
    assert "is 2560x512; a skybox strip holds six square faces side by side" in line


def test_a_folder_may_mix_strips_and_faces(tmp_path: Path, golden_dir: Path, golden_strip: np.ndarray) -> None:
    skybox = copy_golden_inputs(golden_dir, tmp_path)
    other = "9d70475d142140da899ba96edd92d654"
    folder = skybox / GOLDEN_SCAN / "matterport_skybox_images"
    for slot, face in enumerate(_faces_upscaled(golden_strip)):
        cv2.imwrite(str(folder / face_name(other, slot)), face, [cv2.IMWRITE_JPEG_QUALITY, 100])
    source = find_source(skybox, GOLDEN_SCAN)
    np.testing.assert_array_equal(load_strip(source, GOLDEN_VP), golden_strip)
    assert load_strip(source, other).shape == golden_strip.shape
