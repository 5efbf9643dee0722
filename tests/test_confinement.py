"""The confinement rule (stack.model.urdf_meshes, issues 14 and 26), run through track.py's main
as a user runs it: a package:// mesh is read only inside the folder of the package it names, a path
only inside the URDF's folder, a Collada texture only inside the root of its mesh; after ``..``
and symbolic links are resolved. The URDF lies beside a secret file (and another one lies
beside the URDF's folder): its bytes are in no output, neither the --html page, nor the run's
files, nor stdout and stderr."""

import base64
from pathlib import Path

import pytest

from stack.cli.track import main
from stack.model.catalogue import shipped_urdf_dir
from stack.model.urdf_meshes import resolve
from tests.test_viz_meshcat import html_commands

SHIPPED = (shipped_urdf_dir() / "two_link.urdf").read_text()
RUN = ["--no-plot", "--duration", "0.5"]
COLLADA = """<?xml version="1.0" encoding="utf-8"?>
<COLLADA xmlns="http://www.collada.org/2005/11/COLLADASchema" version="1.4.1">
  <library_images>{images}</library_images>
  <library_geometries><geometry id="g"><mesh>
    <source id="p"><float_array id="pa" count="9">0 0 0 0.1 0 0 0 0.1 0</float_array>
      <technique_common><accessor source="#pa" count="3" stride="3"><param name="X"
        type="float"/><param name="Y" type="float"/><param name="Z" type="float"/></accessor>
      </technique_common></source>
    <vertices id="v"><input semantic="POSITION" source="#p"/></vertices>
    <triangles count="1"><input semantic="VERTEX" source="#v" offset="0"/><p>0 1 2</p>
    </triangles></mesh></geometry></library_geometries>
  <library_visual_scenes><visual_scene id="s"><node id="n"><instance_geometry url="#g"/>
  </node></visual_scene></library_visual_scenes>
  <scene><instance_visual_scene url="#s"/></scene>
</COLLADA>
"""
BASE_BOX = '<geometry><box size="0.15 0.15 0.05"/></geometry>'
TIP_SPHERE = '<geometry><sphere radius="0.03"/></geometry>'
SECRET = b"secret-token-4242 beside the URDF\n"  # robot/secret.txt
FAR = b"secret-token-9191 beside its folder\n"  # secret.txt, beside robot/
INSIDE_PNG = b"\x89PNG\r\n\x1a\n inside texture"


def with_mesh(uri: str, tip: str | None = None) -> str:
    text = SHIPPED.replace(BASE_BOX, f'<geometry><mesh filename="{uri}"/></geometry>', 1)
    if tip is not None:
        text = text.replace(TIP_SPHERE, f'<geometry><mesh filename="{tip}"/></geometry>', 1)
    return text


def write(folder: Path, text: str, name: str = "arm.urdf") -> Path:
    path = folder / name
    path.write_text(text)
    return path


def images(*texts: str) -> str:
    return "".join(f'<image id="i{n}"><init_from>{t}</init_from></image>'
                   for n, t in enumerate(texts))


@pytest.fixture
def robot_folder(tmp_path):
    """robot/arm.urdf beside robot/secret.txt, with its package robot/pkg/meshes (holding
    links to both secrets) and its own robot/meshes; a second secret beside robot/."""
    robot = tmp_path / "robot"
    for sub in ("pkg/meshes", "meshes"):
        (robot / sub).mkdir(parents=True)
    (robot / "secret.txt").write_bytes(SECRET)
    (tmp_path / "secret.txt").write_bytes(FAR)
    (robot / "pkg" / "meshes" / "near.stl").symlink_to(robot / "secret.txt")
    (robot / "pkg" / "meshes" / "far.stl").symlink_to(tmp_path / "secret.txt")
    (robot / "meshes" / "far.stl").symlink_to(tmp_path / "secret.txt")
    (robot / "pkg" / "meshes" / "skin.png").write_bytes(INSIDE_PNG)
    return robot


def run(robot_folder: Path, urdf: Path, *extra: str) -> int:
    return main(["--robot", str(urdf), "--package-dir", str(robot_folder), "--space", "joint",
                 *RUN, "--out", str(robot_folder / "o"), *extra])


def one_error_line(err: str) -> str:
    assert "Traceback" not in err, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


def assert_in_no_output(secret: bytes, folder: Path, out: str, err: str) -> None:
    """``secret`` (raw, or base64 as a data URI holds it) is in no file under ``folder`` but
    itself, in no meshcat command of a page there, and not in stdout or stderr."""
    forms = (secret, base64.b64encode(secret))
    for text in (out, err):
        assert not any(f.decode() in text for f in forms)
    for path in folder.rglob("*"):
        if path.is_symlink() or not path.is_file() or path.read_bytes() in (SECRET, FAR):
            continue
        data = path.read_bytes()
        assert not any(f in data for f in forms), path
        if path.suffix == ".html":
            commands = str(html_commands(data.decode()))
            assert not any(f.decode() in commands for f in forms), path


def inlined(html: Path, data: bytes) -> bool:
    """Whether ``data`` is anywhere in the page's meshcat commands (as a base64 data URI)."""
    return base64.b64encode(data).decode() in str(html_commands(html.read_text()))


# ------------------------------------------------------------------ meshes
@pytest.mark.parametrize("uri, named, root", [
    # a package URI climbing into the URDF's folder, or beside it
    ("package://pkg/../secret.txt", "robot/secret.txt", "robot/pkg"),
    ("package://pkg/meshes/../../secret.txt", "robot/secret.txt", "robot/pkg"),
    ("package://pkg/../../secret.txt", "secret.txt", "robot/pkg"),
    ("package://pkg/meshes/../../../secret.txt", "secret.txt", "robot/pkg"),
    # a symbolic link out of the package: into the URDF's folder, or beside it
    ("package://pkg/meshes/near.stl", "robot/secret.txt", "robot/pkg"),
    ("package://pkg/meshes/far.stl", "secret.txt", "robot/pkg"),
    # a path leaving the URDF's folder
    ("{tmp}/secret.txt", "secret.txt", "robot"),
    ("file://{tmp}/secret.txt", "secret.txt", "robot"),
    ("../secret.txt", "secret.txt", "robot"),
    ("meshes/far.stl", "secret.txt", "robot"),
    ("{tmp}/robot/../secret.txt", "secret.txt", "robot"),
])
def test_a_mesh_outside_its_root_is_refused_unread(uri, named, root, robot_folder, capsys):
    tmp = robot_folder.parent
    urdf = write(robot_folder, with_mesh(uri.format(tmp=tmp)))
    assert run(robot_folder, urdf, "--html", str(robot_folder / "r.html")) == 2
    out, err = capsys.readouterr()
    line = one_error_line(err)
    where = "the URDF's folder" if root == "robot" else "the folder of package 'pkg'"
    assert line.startswith(
        f"track.py: error: mesh URI {uri.format(tmp=tmp)!r} names {str(tmp / named)!r}, "
        f"outside its root {str(tmp / root)!r} ({where}): a package:// URI is read only "
        "inside the package it names"), line
    assert not (robot_folder / "o").exists() and not (robot_folder / "r.html").exists()
    assert_in_no_output(SECRET, tmp, out, err)
    assert_in_no_output(FAR, tmp, out, err)


@pytest.mark.parametrize("uri", ["package://../secret.txt", "package://./secret.txt",
                                 "package:///secret.txt", "package://robot/secret.txt"])
def test_a_package_name_that_is_no_package_folder_resolves_to_nothing(uri, robot_folder, capsys):
    """'..', '.' and '' name no package; a package directory is not itself a package."""
    urdf = write(robot_folder, with_mesh(uri))
    assert run(robot_folder, urdf) == 2
    out, err = capsys.readouterr()
    line = one_error_line(err)
    assert f"1 mesh URI(s) do not resolve, e.g. {uri}; package directories searched: " in line
    assert resolve(uri, robot_folder, [robot_folder]).path is None
    assert_in_no_output(SECRET, robot_folder.parent, out, err)


def test_the_rule_names_each_uri_s_root(robot_folder):
    """The package's folder for a package URI, in the first package directory holding the
    file; the URDF's folder for a path, relative or not."""
    other = robot_folder.parent / "other"
    (other / "pkg").mkdir(parents=True)
    (other / "pkg" / "only_here.stl").write_text("solid a\nendsolid a\n")
    dirs = [robot_folder, other]
    found = resolve("package://pkg/only_here.stl", robot_folder, dirs)
    assert (found.root, found.confined) == (other / "pkg", True)
    found = resolve("package://pkg/meshes/skin.png", robot_folder, dirs)
    assert (found.root, found.confined) == (robot_folder / "pkg", True)
    found = resolve("package://pkg/../pkg/meshes/skin.png", robot_folder, dirs)
    assert found.confined  # `..` that stays inside is fine
    found = resolve("pkg/meshes/skin.png", robot_folder, dirs)
    assert (found.root, found.where, found.confined) == (robot_folder, "the URDF's folder", True)
    absolute = str(robot_folder / "pkg" / "meshes" / "skin.png")
    assert resolve(absolute, robot_folder, dirs).confined
    assert resolve("file://" + absolute, robot_folder, dirs).confined
    assert not resolve("package://pkg/meshes/near.stl", robot_folder, dirs).confined
    assert resolve("secret.txt", robot_folder, dirs).confined  # the URDF's folder is its root


def test_a_mesh_elsewhere_is_read_when_named_as_a_package(robot_folder, tmp_path, capsys):
    """The way out the message names: package://NAME/... with --package-dir holding NAME. An
    absolute path there is refused even with that --package-dir."""
    mesh = tmp_path / "shared" / "box.dae"
    mesh.parent.mkdir()
    mesh.write_text(COLLADA.format(images=""))
    args = ["--space", "joint", *RUN, "--quiet", "--package-dir", str(tmp_path)]
    urdf = write(robot_folder, with_mesh(str(mesh)))
    assert main(["--robot", str(urdf), *args, "--out", str(tmp_path / "a")]) == 2
    assert f"outside its root {str(robot_folder)!r}" in capsys.readouterr().err
    urdf = write(robot_folder, with_mesh("package://shared/box.dae"), "b.urdf")
    assert main(["--robot", str(urdf), *args, "--out", str(tmp_path / "b"),
                 "--html", str(tmp_path / "b.html")]) == 0


# ------------------------------------------------------------------ textures
def test_a_texture_outside_its_mesh_s_root_is_dropped_with_one_warning(robot_folder, capsys):
    """A package mesh's textures stay in its package (not the URDF's folder); a relative
    mesh's in the URDF's folder (the package's texture is inside it)."""
    tmp = robot_folder.parent
    (robot_folder / "pkg" / "meshes" / "link.png").symlink_to(robot_folder / "secret.txt")
    package_refused = ["../../secret.txt", "../../../secret.txt", str(robot_folder / "secret.txt"),
                       "link.png", "/etc/passwd"]
    (robot_folder / "pkg" / "meshes" / "box.dae").write_text(
        COLLADA.format(images=images(*package_refused, "skin.png")))
    relative_refused = ["../../secret.txt", "../meshes/far.stl",
                        "file://" + str(robot_folder / "pkg/meshes/skin.png"), "none.png"]
    (robot_folder / "meshes" / "tip.dae").write_text(
        COLLADA.format(images=images(relative_refused[0], "../pkg/meshes/skin.png",
                                     *relative_refused[1:])))
    urdf = write(robot_folder, with_mesh("package://pkg/meshes/box.dae", "meshes/tip.dae"))
    html = robot_folder / "replay.html"
    assert run(robot_folder, urdf, "--quiet", "--html", str(html)) == 0
    out, err = capsys.readouterr()
    assert_in_no_output(SECRET, tmp, out, err)
    assert_in_no_output(FAR, tmp, out, err)
    why = ["outside the mesh's root"] * 2 + [
        "a file: URI, which the viewer cannot read; write it as a path", "no such file"]
    assert err.strip().splitlines() == [
        f"track.py: warning: texture {t!r} of box.dae not inlined (outside the mesh's root; "
        f"allowed: {robot_folder / 'pkg'})" for t in package_refused
    ] + [
        f"track.py: warning: texture {t!r} of tip.dae not inlined ({w}; allowed: {robot_folder})"
        for t, w in zip(relative_refused, why)
    ]
    assert not inlined(html, Path("/etc/passwd").read_bytes())
    assert inlined(html, INSIDE_PNG)  # the textures inside are kept
    assert (robot_folder / "o" / "summary.json").is_file()  # the run's files were looked at


def test_a_file_that_is_not_a_mesh_is_one_line_before_the_run(robot_folder, capsys):
    junk = robot_folder / "pkg" / "meshes" / "junk.stl"
    junk.write_bytes(bytes(range(256)) * 12)
    urdf = write(robot_folder, with_mesh("package://pkg/meshes/junk.stl"))
    assert run(robot_folder, urdf, "--html", str(robot_folder / "r.html")) == 2
    line = one_error_line(capsys.readouterr().err)
    assert line.startswith(f"track.py: error: the visual geometry of {str(urdf)!r} cannot be "
                           f"built: Could not load resource {junk}")
    assert not (robot_folder / "o").exists()  # refused before the run: nothing written
