"""Calibration files of other tools: written here as each tool writes them, read back, and every
camera's projection compared with the tool's own convention (cv2.projectPoints of R X + T)."""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from light3dpose_ros.calib.load import load_calibration
from light3dpose_ros.calib.rig import CalibrationError
from light3dpose_ros.calib.world import parse_up, up_rotation
from light3dpose_ros.geometry import look_at
from light3dpose_ros.tools import convert_calib as calib_tool

RNG = np.random.default_rng(7)
POINTS = RNG.uniform([-1.5, -1.5, 0.0], [1.5, 1.5, 2.0], size=(50, 3))  # z-up world, metres
TOL_PX = 1e-6


def _rig(n: int = 3) -> list[dict]:
    """n cameras on a 4 m circle, 2 m high, looking at the centre of a z-up world."""
    cams = []
    for i in range(n):
        a = 2 * np.pi * i / n
        R, t = look_at([4 * np.cos(a), 4 * np.sin(a), 2.0], [0, 0, 1.0])
        K = np.array([[1000.0 + 10 * i, 0, 955.5], [0, 1002.0 + 10 * i, 541.25], [0, 0, 1]])
        dist = np.array([-0.21, 0.05, 0.001, -0.0007, 0.01 * i])
        cams.append({"name": f"{i + 1:02d}", "K": K, "dist": dist, "R": R, "t": t, "size": (1920, 1080)})
    return cams


def _source_projection(
    points: np.ndarray, R: np.ndarray, t: np.ndarray, K: np.ndarray, dist: np.ndarray
) -> np.ndarray:
    rvec = cv2.Rodrigues(R)[0]
    return cv2.projectPoints(points.reshape(-1, 1, 3), rvec, t.reshape(3, 1), K, dist)[0].reshape(-1, 2)


def _assert_projects_like(cam, points_ours, points_src, R, t, K, dist) -> None:
    uv, front = cam.project(points_ours)
    assert front.all()
    # only where the distortion model is trusted (r^2 < cam.r2_limit): beyond it pixels grow
    # without bound and two correct implementations part in the last digits
    pc = points_ours @ cam.R.T + cam.t
    trusted = (pc[:, 0] ** 2 + pc[:, 1] ** 2) / pc[:, 2] ** 2 < cam.r2_limit
    assert trusted.sum() >= len(trusted) // 2
    ref = _source_projection(points_src, R, t, K, dist)
    assert np.abs(uv[trusted] - ref[trusted]).max() < TOL_PX


# --- EasyMocap ----------------------------------------------------------------------------------
def _write_easymocap(folder: Path, cams: list[dict], sizes: bool = True) -> None:
    """intri.yml / extri.yml with cv2.FileStorage, EasyMocap's keys and shapes."""
    folder.mkdir(parents=True, exist_ok=True)
    intri = cv2.FileStorage(str(folder / "intri.yml"), cv2.FILE_STORAGE_WRITE)
    extri = cv2.FileStorage(str(folder / "extri.yml"), cv2.FILE_STORAGE_WRITE)
    names = [c["name"] for c in cams]
    intri.write("names", names)
    extri.write("names", names)
    for c in cams:
        n = c["name"]
        intri.write(f"K_{n}", c["K"])
        intri.write(f"dist_{n}", c["dist"].reshape(1, 5))
        if sizes:
            intri.write(f"H_{n}", c["size"][1])
            intri.write(f"W_{n}", c["size"][0])
        extri.write(f"R_{n}", cv2.Rodrigues(c["R"])[0])
        extri.write(f"Rot_{n}", c["R"])
        extri.write(f"T_{n}", c["t"].reshape(3, 1))
    intri.release()
    extri.release()


@pytest.mark.parametrize("which", ["", "intri.yml", "extri.yml"])
def test_easymocap_projects_like_source(tmp_path: Path, which: str) -> None:
    cams = _rig()
    _write_easymocap(tmp_path / "calib", cams)
    calib = load_calibration(tmp_path / "calib" / which if which else tmp_path / "calib")
    assert list(calib.cameras) == [c["name"] for c in cams]
    for c in cams:
        cam = calib.cameras[c["name"]]
        assert (cam.width, cam.height) == c["size"]
        _assert_projects_like(cam, POINTS, POINTS, c["R"], c["t"], c["K"], c["dist"])


def test_easymocap_without_size_uses_twice_the_principal_point(tmp_path: Path) -> None:
    _write_easymocap(tmp_path, _rig(2), sizes=False)
    cam = load_calibration(tmp_path).cameras["01"]
    assert (cam.width, cam.height) == (1911, 1082)  # 2 * (955.5, 541.25)


def test_easymocap_camera_listed_twice_is_refused(tmp_path: Path) -> None:
    cams = _rig(2)
    _write_easymocap(tmp_path, [cams[0], cams[1], cams[0]])
    with pytest.raises(
        CalibrationError,
        match=r"intri\.yml: camera '01': key 'names': listed "
        "twice",
    ):
        load_calibration(tmp_path)


def test_easymocap_missing_key_names_file_camera_key(tmp_path: Path) -> None:
    cams = _rig(2)
    _write_easymocap(tmp_path, cams)
    fs = cv2.FileStorage(str(tmp_path / "extri.yml"), cv2.FILE_STORAGE_WRITE)
    fs.write("names", ["01", "02"])
    fs.write("R_01", cv2.Rodrigues(cams[0]["R"])[0])
    fs.write("T_01", cams[0]["t"].reshape(3, 1))
    fs.write("R_02", cv2.Rodrigues(cams[1]["R"])[0])  # T_02 missing
    fs.release()
    with pytest.raises(CalibrationError, match=r"extri\.yml: camera '02': missing key 'T_02'"):
        load_calibration(tmp_path)


def test_easymocap_world_upside_down_is_refused_then_converted(tmp_path: Path) -> None:
    """A board-defined world with z into the floor: refused; --up -z gives our world back."""
    flip = np.diag([1.0, -1.0, -1.0])  # X_file = flip @ X_ours (z down)
    cams = [dict(c, R=c["R"] @ flip.T) for c in _rig()]
    _write_easymocap(tmp_path, cams)
    with pytest.raises(CalibrationError, match=r"--up -z"):
        load_calibration(tmp_path)
    calib = load_calibration(tmp_path, up="-z")
    pts_file = POINTS @ flip.T
    A = up_rotation(parse_up("-z"))
    for c in cams:
        _assert_projects_like(
            calib.cameras[c["name"]], pts_file @ A.T, pts_file, c["R"], c["t"], c["K"], c["dist"]
        )
        # the floor stays level: the converted world's z is the file's -z
        assert np.allclose(A @ [0, 0, -1.0], [0, 0, 1.0])


# --- Calib.toml ---------------------------------------------------------------------------------
def _write_toml(
    path: Path,
    cams: list[dict],
    scale: float = 1.0,
    ndist: int = 4,
    section: str = "cam_{i}",
    first: int = 1,
    extra: str = "",
) -> None:
    """As Pose2Sim's toml_write / aniposelib's CameraGroup.dump write it (Rodrigues rotation)."""
    out = []
    for i, c in enumerate(cams, start=first):
        K, d = c["K"], c["dist"][:ndist]
        r = cv2.Rodrigues(c["R"])[0].ravel()
        t = c["t"] * scale
        out.append(
            f"[{section.format(i=i)}]\n"
            f'name = "{c["name"]}"\n'
            f"size = [ {float(c['size'][0])}, {float(c['size'][1])}]\n"
            f"matrix = [ [ {float(K[0, 0])!r}, 0.0, {float(K[0, 2])!r}], [ 0.0, {float(K[1, 1])!r}, "
            f"{float(K[1, 2])!r}], [ 0.0, 0.0, 1.0]]\n"
            f"distortions = [ {', '.join(repr(float(x)) for x in d)}]\n"
            f"rotation = [ {', '.join(repr(float(x)) for x in r)}]\n"
            f"translation = [ {', '.join(repr(float(x)) for x in t)}]\n"
            f"fisheye = false\n{extra}\n"
        )
    out.append("[metadata]\nadjusted = false\nerror = 0.0\n")
    path.write_text("".join(out))


def test_pose2sim_toml_projects_like_source(tmp_path: Path) -> None:
    cams = _rig()
    for c in cams:
        c["dist"][4] = 0.0  # Pose2Sim writes k1 k2 p1 p2
    _write_toml(tmp_path / "Calib.toml", cams)
    calib = load_calibration(tmp_path / "Calib.toml")
    for c in cams:
        cam = calib.cameras[c["name"]]
        assert (cam.width, cam.height) == c["size"]
        _assert_projects_like(cam, POINTS, POINTS, c["R"], c["t"], c["K"], c["dist"])


def _anipose_rig() -> tuple[list[dict], np.ndarray]:
    """Our rig re-expressed in camera 0's frame (anipose's world), plus that change X0 = M X."""
    cams = _rig()
    R0, t0 = cams[0]["R"], cams[0]["t"]
    out = [dict(c, R=c["R"] @ R0.T, t=c["t"] - c["R"] @ R0.T @ t0) for c in cams]
    out[0]["R"], out[0]["t"] = np.eye(3), np.zeros(3)
    return out, np.c_[R0, t0]


def test_anipose_camera0_world_in_mm_is_refused_with_the_fix(tmp_path: Path) -> None:
    cams, _ = _anipose_rig()
    _write_toml(tmp_path / "calibration.toml", cams, scale=1000.0, ndist=5, first=0)
    with pytest.raises(CalibrationError, match=r"--units mm"):
        load_calibration(tmp_path / "calibration.toml")
    with pytest.raises(CalibrationError, match=r"camera '01'.s own frame.*--up -y"):
        load_calibration(tmp_path / "calibration.toml", units="mm")


def test_anipose_converted_with_units_and_up_projects_like_source(tmp_path: Path) -> None:
    cams, M = _anipose_rig()
    _write_toml(tmp_path / "calibration.toml", cams, scale=1000.0, ndist=5, first=0)
    calib = load_calibration(tmp_path / "calibration.toml", units="mm", up="-y")
    pts_mm = (POINTS @ M[:, :3].T + M[:, 3]) * 1000.0  # the same points, anipose world
    A = up_rotation(parse_up("-y"))
    assert np.allclose(A, [[1, 0, 0], [0, 0, 1], [0, -1, 0]])
    for c in cams:
        _assert_projects_like(
            calib.cameras[c["name"]],
            pts_mm @ A.T / 1000.0,
            pts_mm,
            c["R"],
            c["t"] * 1000.0,
            c["K"],
            c["dist"],
        )


def test_toml_errors_name_file_camera_key(tmp_path: Path) -> None:
    cams = _rig(2)
    _write_toml(tmp_path / "a.toml", cams, extra="")
    text = (tmp_path / "a.toml").read_text().replace("translation", "translatio", 1)
    (tmp_path / "b.toml").write_text(text)
    with pytest.raises(
        CalibrationError,
        match=r"b\.toml: camera '01' \(table \[cam_1\]\): "
        r"missing key 'translation'",
    ):
        load_calibration(tmp_path / "b.toml")
    (tmp_path / "c.toml").write_text(
        (tmp_path / "a.toml").read_text().replace("fisheye = false", "fisheye = true", 1)
    )
    with pytest.raises(CalibrationError, match=r"c\.toml: camera '01'.*'fisheye'"):
        load_calibration(tmp_path / "c.toml")
    (tmp_path / "d.toml").write_text("[cam_1\nname=")
    with pytest.raises(CalibrationError, match=r"d\.toml: not valid TOML"):
        load_calibration(tmp_path / "d.toml")


# --- ROS camera_calibration YAML + our extrinsics -----------------------------------------------
def _write_ros_yaml(path: Path, c: dict) -> None:
    """The layout camera_calibration / camera_info_manager write."""
    K, d = c["K"], c["dist"]
    P = np.c_[K, np.zeros(3)]
    path.write_text(
        yaml.safe_dump(
            {
                "image_width": c["size"][0],
                "image_height": c["size"][1],
                "camera_name": c["name"],
                "camera_matrix": {"rows": 3, "cols": 3, "data": K.ravel().tolist()},
                "distortion_model": "plumb_bob",
                "distortion_coefficients": {"rows": 1, "cols": 5, "data": d.tolist()},
                "rectification_matrix": {"rows": 3, "cols": 3, "data": np.eye(3).ravel().tolist()},
                "projection_matrix": {"rows": 3, "cols": 4, "data": P.ravel().tolist()},
            },
            sort_keys=False,
        )
    )


def test_ros_camera_info_yaml_with_our_extrinsics(tmp_path: Path) -> None:
    cams = _rig()
    entries = {}
    for c in cams:
        _write_ros_yaml(tmp_path / f"cam{c['name']}.yaml", c)
        entries[c["name"]] = {
            "camera_info_file": f"cam{c['name']}.yaml",
            "R": c["R"].ravel().tolist(),
            "t": c["t"].tolist(),
        }
    (tmp_path / "rig.yaml").write_text(yaml.safe_dump({"cameras": entries}))
    calib = load_calibration(tmp_path / "rig.yaml")
    for c in cams:
        cam = calib.cameras[c["name"]]
        assert (cam.width, cam.height) == c["size"]
        _assert_projects_like(cam, POINTS, POINTS, c["R"], c["t"], c["K"], c["dist"])
    with pytest.raises(
        CalibrationError,
        match=r"cam01\.yaml: a ROS camera_calibration file.*"
        r"camera_info_file",
    ):
        load_calibration(tmp_path / "cam01.yaml")
    entries["01"]["K"] = cams[0]["K"].ravel().tolist()
    (tmp_path / "both.yaml").write_text(yaml.safe_dump({"cameras": entries}))
    with pytest.raises(
        CalibrationError,
        match=r"camera '01': keys \['K'\] and "
        r"'camera_info_file'",
    ):
        load_calibration(tmp_path / "both.yaml")
    del entries["01"]["K"]
    entries["02"]["camera_info_file"] = "missing.yaml"
    (tmp_path / "m.yaml").write_text(yaml.safe_dump({"cameras": entries}))
    with pytest.raises(
        CalibrationError,
        match=r"missing\.yaml: camera '02': camera_info file "
        r"not found",
    ):
        load_calibration(tmp_path / "m.yaml")


# --- convert-calib ------------------------------------------------------------------------------
def test_convert_calib_reads_each_format(tmp_path: Path, capsys) -> None:
    cams, M = _anipose_rig()
    _write_toml(tmp_path / "calibration.toml", cams, scale=1000.0, ndist=5, first=0)
    _write_easymocap(tmp_path / "emc", _rig())
    ok = calib_tool.run(
        argparse.Namespace(
            input=str(tmp_path / "emc"), output=str(tmp_path / "emc.yaml"), cameras=None, units=None, up=None
        )
    )
    assert ok == 0
    assert list(load_calibration(tmp_path / "emc.yaml").cameras) == ["01", "02", "03"]
    bad = calib_tool.run(
        argparse.Namespace(
            input=str(tmp_path / "calibration.toml"),
            output=str(tmp_path / "a.yaml"),
            cameras=None,
            units="mm",
            up=None,
        )
    )
    assert bad == 2 and "--up -y" in capsys.readouterr().err
    assert (
        calib_tool.run(
            argparse.Namespace(
                input=str(tmp_path / "calibration.toml"),
                output=str(tmp_path / "a.yaml"),
                cameras=["02"],
                units="mm",
                up="-y",
            )
        )
        == 0
    )
    calib = load_calibration(tmp_path / "a.yaml")
    assert list(calib.cameras) == ["02"]
    A = up_rotation(parse_up("-y"))  # camera 02's centre, anipose world -> ours
    original = _rig()[1]
    assert np.allclose(
        calib.cameras["02"].center, A @ (M[:, :3] @ (original["R"].T @ -original["t"]) + M[:, 3])
    )
