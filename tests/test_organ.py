"""The organ-like sample (models/bodies/organ.py, issue 23): a gmsh mesh made at build time, a static
load converging under refinement, and child regions picked automatically that cover the surface the
tool can touch, so that wherever the tool goes over the body the coarse mesh hands it to a child
whose fine surface is under it."""

import tempfile
from functools import cache
from pathlib import Path

import numpy as np
import pytest

from fmus.build import load_config
from models.bodies.organ import make
from models.bodyconfig import BodyConfig
from models.errors import ModelError
from models.fe import Dirichlet, FaceSet, Material, face_traction, read_mesh_sets, solve_static, stiffness
from models.regions import outward_normals
from models.units.coarse import WHOLE, pick_region, xy_boxes

pytest.importorskip("gmsh", reason="gmsh (a test extra) does not load here; .ci/run installs the libraries it links")

ROOT = Path(__file__).resolve().parents[1]
ORGAN = ROOT / "models" / "bodies" / "organ.toml"


@cache
def organ(size: float):
    with tempfile.TemporaryDirectory() as folder:
        return read_mesh_sets(make(Path(folder) / "organ.msh", size))


def fixed_and_free(read):
    """(fixed, free) boundary faces: fixed those with every corner in the "fixed" set."""
    mesh = read.mesh
    held = np.zeros(mesh.n_nodes, bool)
    held[read.nodes["fixed"]] = True
    boundary = mesh.boundary_faces()
    loops = np.array(mesh.element.face_corners)
    fixed = held[mesh.cells[boundary.elements[:, None], loops[boundary.faces]]].all(axis=1)
    return (FaceSet(boundary.elements[fixed], boundary.faces[fixed]),
            FaceSet(boundary.elements[~fixed], boundary.faces[~fixed]))


def test_the_sample_is_meshed_by_gmsh_with_its_physical_groups():
    read = organ(0.01)
    mesh = read.mesh
    assert mesh.element.name == "Tet10" and 3_000 <= mesh.n_dofs <= 15_000  # the issue's range
    assert set(read.cells) == {"organ"} and read.cells["organ"].size == mesh.n_elements
    fixed, free = fixed_and_free(read)
    assert len(fixed) > 20 and np.all(np.abs(mesh.nodes[read.nodes["fixed"], 2]) < 1e-12)  # the flat base, nothing else
    centroid, normal = outward_normals(mesh, fixed)
    assert np.allclose(normal, [0, 0, -1], atol=1e-9)
    assert np.array_equal(organ(0.01).mesh.nodes, read_mesh_sets(make(Path(tempfile.mkdtemp()) / "o.msh",
                                                                      0.01)).mesh.nodes)  # made alike every time


def test_a_static_pressure_on_the_organ_converges_under_refinement():
    """A downward traction of 100 Pa on the whole free surface, base fixed, E = 5 kPa, nu = 0.45: the
    deflection at the top of the largest lobe on meshes of edge 20, 14, 10 and 7 mm changes by less
    each time, and by under 1% at the last (the meshes are not nested: gmsh meshes each afresh)."""
    material = Material(5e3, 0.45, 1000.0)
    deflection = []
    for size in (0.02, 0.014, 0.01, 0.007):
        read = organ(size)
        mesh = read.mesh
        fixed, free = fixed_and_free(read)
        f = face_traction(mesh, free, [0.0, 0.0, -100.0])
        held = mesh.face_nodes(fixed)
        u = solve_static(stiffness(mesh, material), f, Dirichlet(mesh.n_dofs, 3 * held[:, None] + np.arange(3)))
        top = np.flatnonzero(np.all(np.isclose(mesh.nodes, [0.045, 0.045, 0.030], atol=1e-9), axis=1))
        assert top.size == 1  # the lobe's pole is a mesh node on every mesh
        deflection.append(u[3 * top[0] + 2])
    change = np.abs(np.diff(deflection)) / np.abs(deflection[1:])
    assert np.all(np.array(deflection) < -3e-4)  # m: it gives way by 0.4 mm
    assert np.all(np.diff(change) < 0) and change[-1] < 0.01, change


@cache
def organ_layers():
    config = load_config(ORGAN)
    return config, BodyConfig.from_dict(config).layers()


def touchable(layers, facing=0.2):
    """Centroids (x, y) of the parent's boundary faces the tool can touch from above."""
    mesh = layers.parent
    held = {(e, f) for e, f in zip(layers.fixed_faces.elements.tolist(), layers.fixed_faces.faces.tolist())}
    boundary = mesh.boundary_faces()
    centroid, normal = outward_normals(mesh, boundary)
    keep = [normal[i, 2] > facing and (e, f) not in held
            for i, (e, f) in enumerate(zip(boundary.elements.tolist(), boundary.faces.tolist()))]
    return centroid[np.array(keep), :2]


def under(mesh, region, xy) -> bool:
    """Whether (x, y) lies in the x-y shadow of a face of ``region``'s cells that is on the body's
    surface and faces up (a triangle's corners; barycentric test)."""
    faces = mesh.boundary_faces(region.elements)
    on_body = {(e, f) for e, f in zip(*(a.tolist() for a in (mesh.boundary_faces().elements,
                                                             mesh.boundary_faces().faces)))}
    loops = np.array(mesh.element.face_corners)
    for e, f in zip(faces.elements.tolist(), faces.faces.tolist()):
        if (e, f) not in on_body:
            continue
        a, b, c = mesh.nodes[mesh.cells[e, loops[f]], :2]
        T = np.column_stack([b - a, c - a])
        if abs(np.linalg.det(T)) < 1e-14:
            continue
        s, t = np.linalg.solve(T, np.asarray(xy) - a)
        if s >= -1e-9 and t >= -1e-9 and s + t <= 1 + 1e-9:
            return True
    return False


def test_automatic_regions_put_a_child_under_the_tool_wherever_it_touches():
    """From no region and from every region, the coarse mesh's choice for a tool over any touchable
    face is a region (never WHOLE), and that region's fine surface is under the tool."""
    config, layers = organ_layers()
    assert 10 <= len(layers.regions) == config["n_regions"] if "n_regions" in config else len(layers.regions) >= 10
    boxes = xy_boxes(layers)
    points = touchable(layers)
    assert len(points) > 100
    misses = []
    for active in [WHOLE, *range(len(layers.regions))]:
        for xy in points:
            inside_active = active != WHOLE and all(boxes[active][0] <= xy) and all(xy <= boxes[active][1])
            if active != WHOLE and not inside_active:
                continue  # a tool moves continuously: it reaches a point from a region whose box holds it
            r = pick_region(boxes, active, [*xy, 0.05])
            if r == WHOLE or not under(layers.parent, layers.regions[r], xy):
                misses.append((active, tuple(xy), r))
    assert not misses, misses[:5]


def test_the_organ_system_checks_against_its_fmus(organ_fmus, tmp_path):
    """models/systems/organ.toml as shipped, against FMUs built from models/bodies/organ.toml: every
    name, size, condition and parameter checks (run --check-only: instantiated, not set up)."""
    from orchestrator.opening import check_units

    text = (ROOT / "models" / "systems" / "organ.toml").read_text().replace("../../fmus/build/organ/", f"{organ_fmus}/")
    (tmp_path / "organ.toml").write_text(text)
    check_units(tmp_path / "organ.toml")
    bad = text.replace('region_index = -1, prepare = "on_switch" }  # any region', 'region_index = 66 }  # any region')
    assert bad != text
    (tmp_path / "bad.toml").write_text(bad)
    with pytest.raises(Exception, match="unit fine: region_index = 66 is above its declared maximum 65"):
        check_units(tmp_path / "bad.toml")


def test_automatic_regions_one_cell_deep_are_refused(tmp_path):
    """A child one cell deep under a pressing tool starts wrong at a hand-over; the build says so."""
    text = ORGAN.read_text().replace('mesh = "organ.py"', f'mesh = "{ROOT / "models" / "bodies" / "organ.py"}"')
    (tmp_path / "thin.toml").write_text(text.replace("region_depth = 0.012", "region_depth = 0.006"))
    with pytest.raises(ModelError, match=r"region_depth 0.006 m is under 1.2 cell edges \(0.011. m here\)"):
        BodyConfig.from_dict(load_config(tmp_path / "thin.toml"))


def _path(t):
    """Press 7 mm into the largest lobe over 0.3 s, then slide 8 mm along x over 0.3 s (smoothly)."""
    ramp = lambda s: 0.5 - 0.5 * np.cos(np.pi * min(max(s, 0.0), 1.0))  # noqa: E731
    return [0.033 + 0.008 * ramp((t - 0.3) / 0.3), 0.045, 0.033 - 0.007 * ramp(t / 0.3)]


def test_a_hand_over_on_the_organ_follows_the_monolithic_body():
    """The tool pressed into the organ and slid across the border of two automatic regions (units,
    no FMI; coarse 10 ms, fine and device 1 ms): the rendered force follows the body refined over
    both regions and solved as one system at 1 ms, through the switch, within 2% of its peak."""
    from models.body import SOFT_TISSUE
    from models.multilayer import MultiLayerMesh
    from models.units.coarse import CoarseUnit
    from models.units.device import DeviceUnit
    from models.units.fine import FineUnit
    from reference.body import ReferenceBody
    from tests.chains import TOOL_KEYS, coarse_interval, hand_region_data
    from tests.layered import DAMPED

    _, layers = organ_layers()
    boxes, active, pick = xy_boxes(layers), WHOLE, []
    for t in np.linspace(0.0, 0.6, 61):
        active = pick_region(boxes, active, _path(t))
        if active != WHOLE and active not in pick:
            pick.append(active)
    assert len(pick) == 2  # the slide crosses one border
    two = MultiLayerMesh(layers.parent, [layers.regions[k].elements for k in pick], layers.child_element,
                         layers.subdivision, layers.fixed_faces, tool_boxes=[layers.tool_boxes[k] for k in pick])
    width = max(3 * r.shared_nodes.size for r in two.regions)
    h, intervals = 1e-3, 60
    coarse = CoarseUnit(two, SOFT_TISSUE, DAMPED, 10 * h, width, region=0)
    fines = [FineUnit(two, SOFT_TISSUE, DAMPED, h, r, width) for r in range(2)]
    device = DeviceUnit(h, trajectory=_path)
    coarse.start()
    log, active = [], coarse.active
    for n in range(intervals):
        fine = fines[coarse.active]
        if coarse.active != active:
            hand_region_data(coarse, fine)
            fine.take_over(*coarse.hand_over(), device.force, device.x)
            active = coarse.active
        coarse_interval(coarse, fine, n, h, device=device,
                        on_step=lambda t: log.append((device.rendered_force[2], coarse.active)))
    both = np.unique(np.concatenate([r.elements for r in two.regions]))
    body = ReferenceBody(MultiLayerMesh(layers.parent, [both], layers.child_element, layers.subdivision,
                                        layers.fixed_faces), SOFT_TISSUE, DAMPED, h)
    device, ref = DeviceUnit(h, trajectory=_path), []
    for k in range(len(log)):
        port = body.tool_outputs(device.x, k * h)
        device.set_tool(**{key: port[key] for key in TOOL_KEYS})
        device.step(k * h)
        body.step(k * h, device.x, device.force)
        ref.append(device.rendered_force[2])
    force, region, ref = np.array([f for f, _ in log]), np.array([r for _, r in log]), np.array(ref)
    assert list(np.unique(region)) == [0, 1] and np.count_nonzero(np.diff(region)) == 1
    assert ref.max() > 0.03  # N: pressing through the switch
    assert np.abs(force - ref).max() < 0.02 * ref.max()


def test_what_the_readme_says_of_the_organ_is_what_it_is():
    """README: "three fused lobes, 6,400 Tet10 DOFs, 66 automatic regions", from the body as built."""
    text = " ".join((ROOT / "README.md").read_text().split())
    said = "three fused lobes, 6,400 Tet10 DOFs, 66 automatic regions"
    assert said in text
    config, layers = organ_layers()
    assert layers.parent.element.name == "Tet10" and round(layers.parent.n_dofs, -2) == 6400
    assert len(layers.regions) == 66 and config["regions"] == "auto"
