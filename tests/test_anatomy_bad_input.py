"""Centerline extraction and mesh inspection on meshes they cannot use (issue 14, point 9).

Each case runs the command line in-process (``magdrake.cli.main``) and asserts exit code 2 with
one line that names the file or the option and says what was expected; never a traceback.  The
cases are the ones a fuzz of the anatomy commands found: a single triangle, a non-manifold
mesh, garbage bytes named ``.stl``, an empty file, faces that reference missing vertices, and
absurd ``--voxel-size`` values (a tiny one used to overflow the voxel count and fail in numpy).
"""
from __future__ import annotations

import numpy as np
import pytest

from magdrake.cli import main
from magdrake.models.anatomy.anatomy_files import bundled_anatomy_dir


def _run(capsys, *argv) -> tuple[int, str, str]:
    code = main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


def _one_line_error(err: str) -> str:
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("magdrake: error: "), err
    assert "Traceback" not in err
    return lines[0]


def _write_obj(path, verts, faces):
    with open(path, "w") as fh:
        for v in verts:
            fh.write("v %r %r %r\n" % tuple(float(x) for x in v))
        for f in faces:
            fh.write("f %d %d %d\n" % tuple(int(i) + 1 for i in f))
    return path


@pytest.fixture
def bad_meshes(tmp_path):
    tri = _write_obj(tmp_path / "triangle.obj", [[0, 0, 0], [0.01, 0, 0], [0, 0.01, 0]], [[0, 1, 2]])
    # a closed tetrahedron with two extra fins on edge (0, 1): that edge has four faces
    verts = [[0, 0, 0], [0.02, 0, 0], [0, 0.02, 0], [0, 0, 0.02], [0.02, 0.02, 0.02], [-0.02, 0.01, 0.01]]
    faces = [[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2], [0, 1, 4], [0, 1, 5]]
    nonmanifold = _write_obj(tmp_path / "nonmanifold.obj", verts, faces)
    garbage = tmp_path / "garbage.stl"
    garbage.write_bytes(np.random.default_rng(3).integers(0, 256, 3000, dtype=np.uint8).tobytes())
    empty = tmp_path / "empty.stl"
    empty.write_bytes(b"")
    dangling = tmp_path / "dangling.obj"
    dangling.write_text("v 0 0 0\nv 0.01 0 0\nv 0 0.01 0\nf 1 2 9\n")
    return dict(tri=tri, nonmanifold=nonmanifold, garbage=garbage, empty=empty, dangling=dangling)


@pytest.mark.parametrize("case, words", [
    ("tri", "encloses no volume"),
    ("nonmanifold", "1 non-manifold edge(s) (shared by more than two faces); expected a manifold"),
    ("garbage", "not an STL file: its 3000 bytes are neither a binary STL"),
    ("empty", "the file is empty (0 bytes)"),
    ("dangling", "references vertex 9 but the file has 3 vertices"),
])
def test_centerline_of_an_unusable_mesh_is_one_line_naming_the_file(bad_meshes, tmp_path, capsys, case, words):
    path = bad_meshes[case]
    code, _, err = _run(capsys, "anatomy", "centerline", str(path), "--out", str(tmp_path / "c.csv"))
    line = _one_line_error(err)
    assert code == 2 and str(path) in line and words in line, line
    assert not (tmp_path / "c.csv").exists()


@pytest.mark.parametrize("case, words", [
    ("garbage", "not an STL file"),
    ("empty", "the file is empty"),
    ("dangling", "references vertex 9"),
])
def test_inspect_of_an_unreadable_mesh_is_one_line_naming_the_file(bad_meshes, capsys, case, words):
    code, _, err = _run(capsys, "anatomy", "inspect", str(bad_meshes[case]))
    line = _one_line_error(err)
    assert code == 2 and str(bad_meshes[case]) in line and words in line, line


def test_inspect_reports_the_defects_of_a_readable_but_broken_mesh(bad_meshes, capsys):
    """inspect's job is to list defects: a single triangle and a non-manifold mesh are reported,
    with exit 0, not refused."""
    code, out, _ = _run(capsys, "anatomy", "inspect", str(bad_meshes["nonmanifold"]))
    assert code == 0 and "1 non-manifold edges" in out and "not watertight: 4 boundary edges in 2 loop(s)" in out
    code, out, _ = _run(capsys, "anatomy", "inspect", str(bad_meshes["tri"]))
    assert code == 0 and "3 boundary edges in 1 loop(s)" in out


LUMEN = bundled_anatomy_dir() / "vascular_phantom_lumen.obj"


@pytest.mark.parametrize("value, words", [
    ("0", "voxel_size must be a positive length in metres, got 0.0"),
    ("-1", "voxel_size must be a positive length in metres"),
    ("nan", "voxel_size must be a positive length in metres"),
    ("10", "voxel size 10 m is not small against"),
    # 2e22 voxels: the count must not overflow int64 (it did, and numpy failed with "array is too big")
    ("1e-9", "voxel size 1e-09 m gives a 100000006 x 54000006 x 4000006 grid"),
])
def test_absurd_voxel_sizes_are_refused_with_the_accepted_size(tmp_path, capsys, value, words):
    code, _, err = _run(capsys, "anatomy", "centerline", str(LUMEN), "--out", str(tmp_path / "c.csv"),
                        f"--voxel-size={value}")
    line = _one_line_error(err)
    assert code == 2 and words in line, line
    if value == "1e-9":
        assert "--voxel-size" in line and "use a voxel size of at least" in line


def test_voxel_size_option_and_progress_lines(tmp_path, capsys):
    """--voxel-size sets the grid (reported in the summary) and --progress prints each stage
    with its time on stderr; the centerline still reaches the phantom's four ends."""
    out_csv = tmp_path / "c.csv"
    code, out, err = _run(capsys, "anatomy", "centerline", str(LUMEN), "--out", str(out_csv),
                          "--voxel-size", "0.0008", "--progress")
    assert code == 0, err
    assert "voxel size 0.8 mm" in out and "4 ends" in out
    stages = [ln for ln in err.splitlines() if ln.startswith("centerline: ")]
    assert len(stages) >= 4 and all(" s (" in ln for ln in stages), err
    assert any(ln.startswith("centerline: write ") for ln in stages)
    data = np.loadtxt(out_csv, delimiter=",", skiprows=1)
    assert data.shape[1] == 5 and len(data) > 20
    # without --progress a small file prints no stage lines
    code, _, err = _run(capsys, "anatomy", "centerline", str(LUMEN), "--out", str(out_csv), "--voxel-size", "0.0008")
    assert code == 0 and not [ln for ln in err.splitlines() if ln.startswith("centerline: ")]


def test_centerline_refuses_a_missing_output_folder_before_extracting(tmp_path, capsys):
    code, _, err = _run(capsys, "anatomy", "centerline", str(LUMEN), "--out", str(tmp_path / "no" / "c.csv"))
    line = _one_line_error(err)
    assert code == 2 and "does not exist" in line and str(tmp_path / "no") in line
