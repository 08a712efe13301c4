"""`mobman calibrate camera` on rendered chessboards of known intrinsics; the bridge reads what it writes."""

import subprocess
import sys

import cv2
import numpy as np
import pytest

from services.camera.calibration import (
    Calibration,
    Undistorter,
    load_calibration,
    save_calibration,
)
from services.camera.exceptions import CalibrationError
from shared.cli import main as mobman
from tests.camera.chessboard import render_views

K_TRUE = np.array([[560.0, 0, 322.0], [0, 560.0, 236.0], [0, 0, 1]])
DIST_TRUE = np.array([-0.20, 0.08, 0.0, 0.0, 0.0])
SIZE = (640, 480)
PATTERN = (9, 6)
SQUARE = 0.025


@pytest.fixture(scope="module")
def board_folder(tmp_path_factory):
    folder = tmp_path_factory.mktemp("boards")
    for i, image in enumerate(render_views(K_TRUE, DIST_TRUE, SIZE, PATTERN, SQUARE, 8, seed=3)):
        cv2.imwrite(str(folder / f"board_{i:02d}.png"), image)
    cv2.imwrite(str(folder / "no_board.png"), np.full((480, 640, 3), 128, np.uint8))
    return folder


@pytest.fixture(scope="module")
def calibrated(board_folder, tmp_path_factory):
    """What ``mobman calibrate camera`` printed and wrote (one run for the module: it takes seconds)."""
    out = tmp_path_factory.mktemp("cal") / "camera.yaml"
    proc = subprocess.run([sys.executable, "-m", "shared.cli", "calibrate", "camera", "--images", str(board_folder),
                           "--board", "9x6", "--square", "0.025", "--out", str(out)], capture_output=True, text=True, check=False)
    assert proc.returncode == 0, proc.stderr
    return load_calibration(out), proc.stdout


def test_calibration_recovers_the_rendered_camera(calibrated):
    cal, text = calibrated
    assert (cal.width, cal.height) == SIZE
    assert np.allclose(np.diag(cal.K)[:2], np.diag(K_TRUE)[:2], rtol=0.01)
    assert np.allclose(cal.K[:2, 2], K_TRUE[:2, 2], atol=3.0)
    # k1/k2 trade off against each other; what matters is the model: the same pixel -> the same ray.
    # (Inside the part of the image the boards covered; a 1 px principal-point error is absorbed by the poses.)
    u, v = np.meshgrid(np.linspace(80, 560, 16), np.linspace(60, 420, 12))
    pix = np.stack([u.ravel(), v.ravel()], -1).reshape(-1, 1, 2).astype(np.float64)
    rays_true = cv2.undistortPoints(pix, K_TRUE, DIST_TRUE).reshape(-1, 2)
    rays_est = cv2.undistortPoints(pix, cal.K, cal.dist).reshape(-1, 2)
    assert np.max(np.linalg.norm(rays_true - rays_est, axis=1)) * K_TRUE[0, 0] < 4.0
    assert 0.0 < cal.rms < 0.5
    assert f"reprojection error (RMS): {cal.rms:.3f} px" in text and "no_board.png: no board" in text




def test_undistorting_with_the_estimate_straightens_the_board(board_folder, calibrated):
    """Corners found in an undistorted view fit a homography (a pinhole image of a plane) far better."""
    cal = calibrated[0]
    images = [cv2.imread(str(p)) for p in sorted(board_folder.glob("board_*.png"))]

    def homography_residual(img):
        gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        ok, corners = cv2.findChessboardCorners(gray, PATTERN)
        assert ok
        grid = np.mgrid[0:9, 0:6].T.reshape(-1, 2).astype(np.float32)
        H, _ = cv2.findHomography(grid, corners.reshape(-1, 2))
        proj = cv2.perspectiveTransform(grid.reshape(-1, 1, 2), H).reshape(-1, 2)
        return float(np.sqrt(np.mean(np.sum((proj - corners.reshape(-1, 2)) ** 2, axis=1))))

    raw = [homography_residual(im) for im in images]
    straight = [homography_residual(Undistorter(cal)(im)) for im in images]
    assert np.mean(straight) < 0.6 * np.mean(raw) and max(straight) < 0.35, (raw, straight)


def test_too_few_boards_and_bad_files_are_clear_errors(tmp_path, capsys):
    (tmp_path / "imgs").mkdir()
    cv2.imwrite(str(tmp_path / "imgs" / "grey.png"), np.full((100, 100, 3), 128, np.uint8))
    code = mobman(["calibrate", "camera", "--images", str(tmp_path / "imgs"), "--out", str(tmp_path / "c.yaml")])
    assert code == 2 and "found in 0 images" in capsys.readouterr().err
    (tmp_path / "bad.yaml").write_text("%YAML:1.0\n---\nimage_width: 10\n")
    with pytest.raises(CalibrationError):
        load_calibration(tmp_path / "bad.yaml")
    with pytest.raises(CalibrationError):
        load_calibration(tmp_path / "missing.yaml")


def test_save_load_round_trip_and_scaling(tmp_path):
    cal = Calibration(640, 480, K_TRUE, DIST_TRUE, 0.12)
    save_calibration(tmp_path / "c.yaml", cal)
    back = load_calibration(tmp_path / "c.yaml")
    assert np.allclose(back.K, cal.K) and np.allclose(back.dist, cal.dist) and back.rms == pytest.approx(0.12)
    half = back.scaled(320, 240)
    assert half.K[0, 0] == pytest.approx(280.0) and half.K[1, 2] == pytest.approx(118.0)
    with pytest.raises(CalibrationError):
        back.scaled(320, 320)
