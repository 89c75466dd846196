"""Hostile input (issue 14): size limits checked up front, extreme numbers, odd files, long names.
Every case is one line on stderr and exit 2 before any heavy work, or a correct result."""

import os
import struct
import subprocess
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest

import idm
from idm import limits
from idm.scene import SceneError

ROOT = Path(__file__).resolve().parents[1]


def cli(*args, env=None, cwd=None, timeout=120):
    """Run ``python -m harness.cli`` in a fresh process (what a user types); (code, stdout, stderr)."""
    e = dict(os.environ, PYTHONPATH=str(ROOT), **(env or {}))
    p = subprocess.run([sys.executable, "-m", "harness.cli", *args], capture_output=True, text=True,
                       env=e, cwd=cwd, timeout=timeout)
    return p.returncode, p.stdout, p.stderr


def one_line_error(code, err, *words):
    assert code == 2, err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    for w in words:
        assert w in err, err


def sphere_toml(path, displacement='{texture = "constant"}', radius=1.0, camera=""):
    path.write_text(f"""
[camera]
eye = [0.0, -4.0, 0.0]
look_at = [0.0, 0.0, 0.0]
up = [0.0, 0.0, 1.0]
resolution = [8, 8]
{camera}
[[objects]]
surface = "sphere"
radius = {radius!r}
displacement = {displacement}
""")
    return path


def png_declaring(path, width, height):
    """A valid PNG header declaring width x height, with a few rows of data (a decoder bomb)."""
    def chunk(tag, data):
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"\0" * (width + 1) * 8))
                     + chunk(b"IEND", b""))
    return path


# --------------------------------------------------------------------------- size limits

@pytest.mark.parametrize("args, words", [
    (["--resolution", "100000x100000"], ["100000 x 100000 pixels", "--resolution", "--memory-limit"]),
    (["-k", "100000"], ["reference mesh", "--subdivisions", "--memory-limit"]),
    (["--dicing-rate", "1e-9"], ["reference mesh", "--dicing-rate", "--memory-limit"]),
])
def test_run_refuses_sizes_beyond_the_memory_limit(tmp_path, args, words):
    code, _, err = cli("run", "default", "-q", "--out", str(tmp_path / "r"), *args, "--memory-limit", "8G")
    one_line_error(code, err, "needs about", *words)
    assert not (tmp_path / "r").exists()


def test_generator_and_tiles_are_checked_before_they_are_built(tmp_path):
    big = sphere_toml(tmp_path / "big.toml", '{texture = "cube", params = { size = [20000, 20000] }}')
    code, _, err = cli("run", str(big), "-q", "--out", str(tmp_path / "r"), "--memory-limit", "8G")
    one_line_error(code, err, "params.size", "20000 x 20000", "--memory-limit")
    tiled = sphere_toml(tmp_path / "tiled.toml", '{texture = "noise", params = { size = [64, 32] }, tiles = [4000, 4000]}')
    code, _, err = cli("run", str(tiled), "-q", "--out", str(tmp_path / "r"), "--memory-limit", "8G")
    one_line_error(code, err, "tiles", "fewer tiles")


def test_png_declaring_a_huge_size_is_refused_from_its_header(tmp_path):
    png_declaring(tmp_path / "bomb.png", 20000, 20000)
    assert (tmp_path / "bomb.png").stat().st_size < 2000
    scene = sphere_toml(tmp_path / "s.toml", '{texture = "bomb.png"}')
    code, _, err = cli("run", str(scene), "-q", "--out", str(tmp_path / "r"), "--memory-limit", "8G")
    one_line_error(code, err, "bomb.png", "20000 x 20000 pixels", "smaller image")


def test_memory_error_of_a_generator_is_not_called_an_unreadable_image(tmp_path):
    # a real MemoryError: the address space capped at 2 GiB, the limit check raised out of the way
    scene = sphere_toml(tmp_path / "s.toml", '{texture = "cube", params = { size = [30000, 20000] }}')
    code = ("import resource, sys; resource.setrlimit(resource.RLIMIT_AS, (3 << 30, 3 << 30)); "
            "from harness.cli import main; sys.exit(main(['run', sys.argv[1], '-q', '--out', sys.argv[2]]))")
    p = subprocess.run([sys.executable, "-c", code, str(scene), str(tmp_path / "r")], capture_output=True, text=True,
                       env=dict(os.environ, PYTHONPATH=str(ROOT), IDM_MEMORY_LIMIT="1T"), timeout=120)
    one_line_error(p.returncode, p.stderr, "ran out of memory")
    assert "readable image" not in p.stderr


def test_limits_parse_sizes_and_estimates_scale():
    assert limits.parse_size("8G") == 8 << 30 and limits.parse_size("512M") == 512 << 20
    assert limits.parse_size("1000") == 1000
    for bad in ("", "-1G", "12Q", "inf", "0"):
        with pytest.raises(ValueError):
            limits.parse_size(bad)
    assert limits.pixel_bytes(200, 100) == 2 * limits.pixel_bytes(100, 100)


def test_mesh_estimate_matches_the_built_mesh():
    import reference_mesh
    from reference_mesh.grid import grid_triangles

    for name in ("default", "plane-noise", "fig6-spikes"):
        scene = idm.load_scene(name)
        for k in (1, 2):
            built = reference_mesh.build(scene, k).n_triangles
            estimate = sum(grid_triangles(o, k) for o in scene.objects)
            assert built <= estimate <= 1.02 * built, (name, k, built, estimate)


# --------------------------------------------------------------------------- extreme numbers

@pytest.mark.parametrize("args, words", [
    (["run", "--tolerance", "inf"], ["--tolerance", "finite"]),
    (["run", "--dicing-rate", "inf"], ["--dicing-rate", "finite"]),
    (["trace", "default", "--ray", "1e308", "0", "0", "-1", "0", "0"], ["--ray", "origin"]),
])
def test_extreme_options_are_one_line_errors(tmp_path, args, words):
    code, _, err = cli(*args, "--out", str(tmp_path / "r"))
    one_line_error(code, err, *words)


@pytest.mark.parametrize("toml, key", [
    (dict(radius=1e308), "objects[0]"),
    (dict(displacement='{texture = "noise", scale = 1e308}'), "objects[0].displacement"),
    (dict(radius=1e-200), "objects[0]"),
    (dict(camera="fov_y_deg = 1e-300"), "camera.fov_y_deg"),
])
def test_extreme_scene_numbers_are_refused(tmp_path, toml, key):
    scene = sphere_toml(tmp_path / "s.toml", **toml)
    code, _, err = cli("run", str(scene), "-q", "--out", str(tmp_path / "r"))
    one_line_error(code, err, key)


def test_eye_far_away_is_named_as_such_not_as_a_parallel_up_vector():
    d = {"camera": {"eye": [1e308, 0.0, 0.0], "look_at": [0.0, 0.0, 0.0]}, "objects": [{"surface": "sphere"}]}
    with pytest.raises(SceneError, match="camera.eye") as info:
        idm.load_scene(d)
    assert "parallel" not in str(info.value)
    d["camera"]["eye"] = [1e-200, 3e-200, 0.0]      # tiny but valid: a frame exists
    d["camera"]["look_at"] = [0.0, 0.0, 0.0]
    d["camera"]["up"] = [0.0, 0.0, 1.0]
    assert np.isfinite(idm.load_scene(d).camera.right).all()


# --------------------------------------------------------------------------- odd files and names

def test_corrupt_png_is_one_line_without_a_libpng_line(tmp_path):
    png_declaring(tmp_path / "ok.png", 16, 16)
    data = bytearray((tmp_path / "ok.png").read_bytes())
    data[12:16] = b"\0\0\0\0"                     # the IHDR tag
    (tmp_path / "bad.png").write_bytes(bytes(data))
    scene = sphere_toml(tmp_path / "s.toml", '{texture = "bad.png"}')
    code, _, err = cli("run", str(scene), "-q", "--out", str(tmp_path / "r"))
    one_line_error(code, err, "bad.png")
    assert not err.startswith("libpng")


def test_folder_and_symlink_loop_are_named_as_such(tmp_path):
    (tmp_path / "folder.toml").mkdir()
    os.symlink(tmp_path / "b.toml", tmp_path / "a.toml")
    os.symlink(tmp_path / "a.toml", tmp_path / "b.toml")
    code, _, err = cli("run", str(tmp_path / "folder.toml"), "-q", "--out", str(tmp_path / "r"))
    one_line_error(code, err, "is a folder")
    code, _, err = cli("run", str(tmp_path / "a.toml"), "-q", "--out", str(tmp_path / "r"))
    one_line_error(code, err, "symbolic link loop")
    scene = sphere_toml(tmp_path / "s.toml", '{texture = "a.toml"}')
    code, _, err = cli("run", str(scene), "-q", "--out", str(tmp_path / "r"))
    one_line_error(code, err, "symbolic link loop", "displacement.texture")


def test_very_long_scene_name_writes_a_report(tmp_path):
    from harness.report.outdir import SLUG_MAX, slugify

    name = "x" * 5000
    slug = slugify(name)
    assert len(slug) <= SLUG_MAX and slugify(name + "y") != slug
    scene = sphere_toml(tmp_path / "s.toml")
    scene.write_text(f'name = "{name}"\n' + scene.read_text())
    code, out, err = cli("run", str(scene), "-q", "--no-bump", "--no-annotated", cwd=tmp_path, timeout=300)
    assert code == 0, err
    reports = list((tmp_path / "reports").iterdir())
    assert len(reports) == 1 and (reports[0] / "index.html").is_file() and len(reports[0].name) <= SLUG_MAX
