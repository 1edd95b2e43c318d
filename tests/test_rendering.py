"""Fast rendering: decimated visual meshes must look like the originals, leave physics alone, cache safely."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported

import importlib.util
import logging
import multiprocessing
import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from camvla_suite import rendering

ASSETS = Path(importlib.util.find_spec("robosuite").submodule_search_locations[0]) / "models" / "assets"
PANDA_OBJ = ASSETS / "robots/panda/obj_meshes/link5_vis/link5_vis_0.obj"  # 3253 faces, has UVs
PANDA_OBJ_BIG = ASSETS / "robots/panda/obj_meshes/link1_vis/link1_vis.obj"  # 12516 faces
HAND_STL = ASSETS / "grippers/meshes/panda_gripper/hand_vis.stl"  # 7078 faces, binary STL
MJOBJ_GEOM = 5  # mujoco.mjtObj.mjOBJ_GEOM
TINY_BUDGET = 2000  # face budget of the hand-written test scenes (a few meshes, not a robot)


class _TinyModel:
    """The two attributes of a robosuite model that :func:`apply_fast_rendering` uses."""

    def __init__(self, xml: str):
        self.root = ET.fromstring(xml)
        self.asset = self.root.find("asset")

    def compile(self):
        import mujoco

        return mujoco.MjModel.from_xml_string(ET.tostring(self.root, encoding="unicode"))


def _tiny_xml(meshes: dict[str, Path], body: str, compiler: str = 'inertiagrouprange="0 0"', extra_asset=""):
    mesh_xml = "".join(f'<mesh name="{name}" file="{path}"/>' for name, path in meshes.items())
    return f"""<mujoco><compiler angle="radian" {compiler}/>
      <asset>{mesh_xml}{extra_asset}
        <texture name="tex" type="2d" builtin="checker" width="8" height="8"/>
        <material name="floormat" reflectance="0.3" texture="tex"/>
        <material name="texmat" texture="tex"/>
      </asset>
      <worldbody><geom name="floor" type="plane" size="1 1 .1" material="floormat"/>{body}</worldbody>
      </mujoco>"""


def _mesh_file(model: _TinyModel, name: str) -> str:
    return next(m for m in model.asset.findall("mesh") if m.get("name") == name).get("file")


def _geom_mesh(model: _TinyModel, name: str) -> str:
    return next(g for g in model.root.iter("geom") if g.get("name") == name).get("mesh")


def _compiled_faces(mj_model, mesh_name: str) -> int:
    import mujoco

    return int(mj_model.mesh_facenum[mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_MESH, mesh_name)])


# ----------------------------------------------------------------------------------------------
# Model editing on tiny hand-written models (no robosuite env)


def test_decimates_visual_meshes_only_and_clones_shared_ones(tmp_path):
    body = """<body name="b" pos="0 0 1"><freejoint/><inertial pos="0 0 0" mass="1" diaginertia=".1 .1 .1"/>
        <geom name="vis_a" type="mesh" mesh="a" contype="0" conaffinity="0" group="1"/>
        <geom name="vis_b" type="mesh" mesh="b" contype="0" conaffinity="0" group="1"/>
        <geom name="col_b" type="mesh" mesh="b" group="0"/>
        <geom name="col_c" type="mesh" mesh="c" group="0"/></body>"""
    meshes = {"a": PANDA_OBJ_BIG, "b": HAND_STL, "c": PANDA_OBJ}
    model = _TinyModel(_tiny_xml(meshes, body))
    before = model.compile()

    report = rendering.apply_fast_rendering(model, target_faces=TINY_BUDGET, cache_dir=tmp_path / "cache")

    # a: visual only, swapped in place. b: shared, so the visual geom gets a decimated clone and
    # the collision geom keeps the original. c: collision only, untouched.
    assert Path(_mesh_file(model, "a")).parent == tmp_path / "cache"
    assert _mesh_file(model, "b") == str(HAND_STL)
    assert _geom_mesh(model, "col_b") == "b"
    assert _geom_mesh(model, "vis_b") == "b" + rendering.CLONE_SUFFIX
    assert Path(_mesh_file(model, "b" + rendering.CLONE_SUFFIX)).parent == tmp_path / "cache"
    assert _mesh_file(model, "c") == str(PANDA_OBJ)
    assert report.meshes_decimated == 2 and report.meshes_failed == 0 and report.cache_misses == 2
    # the floor's mirror pass is gone, the material without reflectance is left alone
    mats = {m.get("name"): m for m in model.asset.findall("material")}
    assert mats["floormat"].get("reflectance") == "0" and report.materials_unreflected == 1

    after = model.compile()
    assert _compiled_faces(after, "a") < 0.25 * _compiled_faces(before, "a")
    assert _compiled_faces(after, "b" + rendering.CLONE_SUFFIX) < 0.25 * _compiled_faces(before, "b")
    assert _compiled_faces(after, "b") == _compiled_faces(before, "b")
    assert report.faces_before == _compiled_faces(before, "a") + _compiled_faces(before, "b")
    assert report.faces_after < 0.25 * report.faces_before
    # physics: the body's mass and inertia come from <inertial>; collision geoms are unchanged
    np.testing.assert_array_equal(after.body_mass, before.body_mass)
    np.testing.assert_array_equal(after.body_inertia, before.body_inertia)
    for g in ("col_b", "col_c"):
        gid = before.geom(g).id
        np.testing.assert_array_equal(after.geom_size[gid], before.geom_size[gid])
        np.testing.assert_array_equal(after.geom_pos[gid], before.geom_pos[gid])


def test_visual_only_rule_follows_defaults_and_inertia(tmp_path):
    # "cls" makes geoms visual-only through a default class; "massive" is visual-only for
    # collisions but inside inertiagrouprange with no <inertial>: its shape sets the body's inertia.
    body = """<body name="b1" childclass="cls"><freejoint/>
          <inertial pos="0 0 0" mass="1" diaginertia=".1 .1 .1"/>
          <geom name="by_default" type="mesh" mesh="a"/></body>
        <body name="b2" pos="1 0 0"><freejoint/>
          <geom name="massive" type="mesh" mesh="c" contype="0" conaffinity="0" group="1"/></body>"""
    xml = _tiny_xml({"a": PANDA_OBJ_BIG, "c": HAND_STL}, body, compiler='inertiagrouprange="0 5"')
    defaults = '<default><default class="cls"><geom contype="0" conaffinity="0" group="1"/></default></default>'
    xml = xml.replace("<asset>", defaults + "<asset>")
    model = _TinyModel(xml)
    before = model.compile()
    report = rendering.apply_fast_rendering(model, target_faces=TINY_BUDGET, cache_dir=tmp_path)
    assert Path(_mesh_file(model, "a")).parent == tmp_path
    assert _mesh_file(model, "c") == str(HAND_STL)
    assert report.meshes_decimated == 1
    after = model.compile()
    np.testing.assert_array_equal(after.body_mass, before.body_mass)
    np.testing.assert_array_equal(after.body_inertia, before.body_inertia)


def test_textured_mesh_with_uvs_is_kept(tmp_path):
    body = """<body name="b"><geom name="g" type="mesh" mesh="a" contype="0" conaffinity="0" group="1"
        material="texmat"/></body>"""
    model = _TinyModel(_tiny_xml({"a": PANDA_OBJ}, body))
    report = rendering.apply_fast_rendering(model, target_faces=TINY_BUDGET, cache_dir=tmp_path)
    assert _mesh_file(model, "a") == str(PANDA_OBJ)
    assert report.skipped == {"a": "textured with UVs"} and report.meshes_decimated == 0
    # the same mesh with an untextured material is decimated (its UVs are dropped)
    model = _TinyModel(_tiny_xml({"a": PANDA_OBJ}, body.replace('material="texmat"', "")))
    assert rendering.apply_fast_rendering(model, target_faces=TINY_BUDGET, cache_dir=tmp_path).meshes_decimated == 1


def test_rejected_cache_entry_falls_back_to_the_original(tmp_path, caplog, monkeypatch):
    body = '<body name="b"><geom name="g" type="mesh" mesh="a" contype="0" conaffinity="0" group="1"/></body>'
    model = _TinyModel(_tiny_xml({"a": HAND_STL}, body))
    # The cache hands back a mesh MuJoCo refuses (no area, no volume): a corrupted or degenerate entry.
    planted = tmp_path / "planted.obj"
    planted.write_text("v 0 0 0\nv 1 0 0\nv 2 0 0\nv 3 0 0\nf 1 2 3\nf 2 3 4\nf 1 3 4\nf 1 2 4\n")
    monkeypatch.setattr(rendering, "decimate_to_cache", lambda source, target, cache: (planted, True, 4))
    with caplog.at_level(logging.WARNING, logger=rendering.__name__):
        report = rendering.apply_fast_rendering(model, target_faces=TINY_BUDGET, cache_dir=tmp_path)
    assert report.meshes_failed == 1 and report.meshes_decimated == 0
    assert _mesh_file(model, "a") == str(HAND_STL)
    assert "MuJoCo rejects" in caplog.text
    model.compile()


def test_flat_result_compiles_with_shell_inertia(tmp_path, monkeypatch):
    # MuJoCo computes a volume for every mesh, even one no inertia is taken from, and refuses a
    # flat one; the visual copy is then marked inertia="shell" (harmless: it carries no inertia).
    body = '<body name="b"><geom name="g" type="mesh" mesh="a" contype="0" conaffinity="0" group="1"/></body>'
    model = _TinyModel(_tiny_xml({"a": HAND_STL}, body))
    flat = tmp_path / "flat.obj"
    flat.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1 2 3\nf 2 4 3\n")
    monkeypatch.setattr(rendering, "decimate_to_cache", lambda source, target, cache: (flat, True, 2))
    report = rendering.apply_fast_rendering(model, target_faces=TINY_BUDGET, cache_dir=tmp_path)
    mesh = model.asset.find("mesh")
    assert report.meshes_decimated == 1 and mesh.get("file") == str(flat) and mesh.get("inertia") == "shell"
    model.compile()


def test_cache_dir_under_a_robosuite_folder_is_not_used(tmp_path):
    # robosuite's edit_model_xml() would rewrite such paths into its package directory.
    body = '<body name="b"><geom name="g" type="mesh" mesh="a" contype="0" conaffinity="0" group="1"/></body>'
    model = _TinyModel(_tiny_xml({"a": HAND_STL}, body))
    report = rendering.apply_fast_rendering(model, target_faces=TINY_BUDGET, cache_dir=tmp_path / "robosuite")
    assert report.meshes_decimated == 0 and "robosuite" in report.skipped["a"]
    assert _mesh_file(model, "a") == str(HAND_STL)


# ----------------------------------------------------------------------------------------------
# Disk cache


def test_cache_hits_and_rebuilds_when_the_source_changes(tmp_path):
    src = tmp_path / "src" / "part.obj"
    src.parent.mkdir()
    shutil.copy(PANDA_OBJ, src)
    cache = tmp_path / "cache"
    path1, hit1, faces1 = rendering.decimate_to_cache(src, 200, cache)
    path2, hit2, faces2 = rendering.decimate_to_cache(src, 200, cache)
    assert (hit1, hit2) == (False, True) and path1 == path2 and faces1 == faces2
    assert rendering._count_faces(".obj", path1.read_bytes()) == faces1
    # a different target is a different file
    assert rendering.decimate_to_cache(src, 400, cache)[0] != path1
    # an edited source (one vertex moved) gets a new key and is rebuilt; the old entry stays
    lines = src.read_text().splitlines(keepends=True)
    i = next(k for k, line in enumerate(lines) if line.startswith("v "))
    x, y, z = map(float, lines[i].split()[1:4])
    lines[i] = f"v {x + 1e-3} {y} {z}\n"
    src.write_text("".join(lines))
    path3, hit3, _ = rendering.decimate_to_cache(src, 200, cache)
    assert not hit3 and path3 != path1 and path1.exists()


def test_crash_mid_write_leaves_no_file(tmp_path, monkeypatch, caplog):
    real_write = rendering._write_obj

    def crashing_write(fh, vertices, faces, header):
        real_write(fh, vertices, faces, header)
        fh.truncate(fh.tell() // 2)  # half a file, then the process "dies"
        raise RuntimeError("simulated crash")

    monkeypatch.setattr(rendering, "_write_obj", crashing_write)
    cache = tmp_path / "cache"
    with pytest.raises(RuntimeError, match="simulated crash"):
        rendering.decimate_to_cache(HAND_STL, 300, cache)
    final = cache / rendering._cache_name(HAND_STL, HAND_STL.read_bytes(), 300)
    assert not final.exists()
    assert list(cache.iterdir()) == []  # the temporary file is cleaned up too

    # through apply_fast_rendering the mesh keeps its original file and the model still compiles
    body = '<body name="b"><geom name="g" type="mesh" mesh="a" contype="0" conaffinity="0" group="1"/></body>'
    model = _TinyModel(_tiny_xml({"a": HAND_STL}, body))
    with caplog.at_level(logging.WARNING, logger=rendering.__name__):
        report = rendering.apply_fast_rendering(model, target_faces=TINY_BUDGET, cache_dir=cache)
    assert report.meshes_failed == 1 and _mesh_file(model, "a") == str(HAND_STL)
    assert "simulated crash" in caplog.text
    model.compile()
    assert list(cache.iterdir()) == []


def _concurrent_builder(barrier, jobs, cache_dir, results):
    """Child process: build the same meshes as its siblings, at the same moment."""
    barrier.wait(timeout=60)
    out = []
    for source, target in jobs:
        path, _, faces = rendering.decimate_to_cache(source, target, cache_dir)
        out.append((str(path), faces, rendering._count_faces(".obj", Path(path).read_bytes())))
    results.put(out)


def test_concurrent_builders_share_one_cache(tmp_path):
    import mujoco
    import trimesh

    ctx = multiprocessing.get_context("spawn")
    jobs = [(str(PANDA_OBJ), 200), (str(HAND_STL), 300)]
    barrier, results = ctx.Barrier(3), ctx.Queue()
    procs = [ctx.Process(target=_concurrent_builder, args=(barrier, jobs, str(tmp_path), results)) for _ in range(3)]
    for p in procs:
        p.start()
    outs = [results.get(timeout=120) for _ in procs]
    for p in procs:
        p.join(timeout=60)
        assert p.exitcode == 0
    # every worker read back a complete file, and all agree on it
    for out in outs:
        assert [(p, f) for p, f, _ in out] == [(p, f) for p, f, _ in outs[0]]
        assert all(faces == read for _, faces, read in out)
    files = sorted(tmp_path.iterdir())
    assert [f.suffix for f in files] == [".obj", ".obj"]  # no temporary leftovers
    for (path, faces, _), (source, _) in zip(outs[0], jobs, strict=True):
        mesh = trimesh.load(path, process=False, force="mesh")
        assert len(mesh.faces) == faces
        mj = mujoco.MjModel.from_xml_string(
            f'<mujoco><asset><mesh name="m" file="{path}"/></asset><worldbody><geom type="mesh" mesh="m"/>'
            "</worldbody></mujoco>"
        )
        assert mj.mesh_facenum[0] == faces
        assert faces < 0.25 * rendering._count_faces(Path(source).suffix, Path(source).read_bytes())


# ----------------------------------------------------------------------------------------------
# robosuite: fast vs full on real tasks

ROBOTS = ["Panda", "Jaco"]  # Jaco shares meshes between its collision and visual geoms
IMAGE = 128


@pytest.fixture(scope="module")
def env_pairs(tmp_path_factory):
    """{robot: {"fast": env, "full": env}} built through the project's env factory, fresh cache."""
    import camvla_suite

    cache = tmp_path_factory.mktemp("mesh_cache")
    pairs = {}
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv(rendering.CACHE_ENV_VAR, str(cache))
        for robot in ROBOTS:
            pairs[robot] = {
                q: camvla_suite.make_env("Lift", robot=robot, image_size=IMAGE, render_quality=q, seed=0)
                for q in ("full", "fast")
            }
    yield pairs
    for pair in pairs.values():
        for env in pair.values():
            env.close()


def _subtree_geoms(sim, root_body: str) -> np.ndarray:
    model = sim.model._model
    root = sim.model.body_name2id(root_body)
    bodies = set()
    for b in range(model.nbody):
        a = b
        while a not in (0, root):
            a = model.body_parentid[a]
        if a == root:
            bodies.add(b)
    return np.flatnonzero(np.isin(model.geom_bodyid, list(bodies)))


def _look_at_quat(pos, target) -> np.ndarray:
    """MuJoCo camera quaternion (camera looks along its -z, y up) looking from pos at target."""
    import mujoco

    z = np.asarray(pos, float) - np.asarray(target, float)
    z /= np.linalg.norm(z)
    x = np.cross([0.0, 0.0, 1.0], z)
    x /= np.linalg.norm(x)
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.column_stack([x, np.cross(z, x), z]).reshape(-1))
    return quat


# (camera, pose override or None): the task's cameras, then frontview moved to two other poses
VIEWS = [
    ("agentview", None),
    ("frontview", None),
    ("sideview", None),
    ("frontview", ((0.9, 1.1, 1.5), (-0.3, 0.0, 1.0))),
    ("frontview", ((-0.2, -1.4, 1.2), (-0.3, 0.0, 1.0))),
]


def _masks(env, camera, override):
    adapter = env.unwrapped
    sim = adapter.sim
    cam = sim.model.camera_name2id(camera)
    saved = sim.model.cam_pos[cam].copy(), sim.model.cam_quat[cam].copy()
    if override is not None:
        sim.model.cam_pos[cam] = override[0]
        sim.model.cam_quat[cam] = _look_at_quat(*override)
        sim.forward()
    try:
        seg = adapter.render_camera(camera, size=(IMAGE, IMAGE), segmentation=True)
        rgb = adapter.render_camera(camera, size=(IMAGE, IMAGE))
    finally:
        sim.model.cam_pos[cam], sim.model.cam_quat[cam] = saved
        sim.forward()
    rs = adapter.rs_env
    is_geom = seg[..., 0] == MJOBJ_GEOM
    robot = is_geom & np.isin(seg[..., 1], _subtree_geoms(sim, rs.robots[0].robot_model.root_body))
    cube = is_geom & np.isin(seg[..., 1], _subtree_geoms(sim, rs.cube.root_body))
    return robot, cube, rgb


def _iou(a, b) -> float:
    return float((a & b).sum() / max((a | b).sum(), 1))


@pytest.mark.robosuite
@pytest.mark.parametrize("robot", ROBOTS)
def test_fast_masks_match_full(env_pairs, robot):
    pair = env_pairs[robot]
    for env in pair.values():
        env.reset(seed=3)
    np.testing.assert_array_equal(pair["fast"].unwrapped.sim.data.qpos, pair["full"].unwrapped.sim.data.qpos)
    cube_views = 0
    for camera, override in VIEWS:
        (r_fast, c_fast, rgb_fast), (r_full, c_full, rgb_full) = (
            _masks(pair[q], camera, override) for q in ("fast", "full")
        )
        label = f"{robot} {camera}{'' if override is None else ' moved to ' + str(override[0])}"
        assert r_full.sum() > 50, f"{label}: robot hardly visible, the test view is useless"
        robot_iou = _iou(r_fast, r_full)
        mean_abs = np.abs(rgb_fast.astype(int) - rgb_full.astype(int)).mean()
        print(f"{label}: robot IoU {robot_iou:.3f} ({r_full.sum()} px)", end="")
        assert robot_iou >= 0.9, label
        if c_full.sum() >= 20:  # the cube is small and may be out of frame or hidden
            cube_views += 1
            print(f", cube IoU {_iou(c_fast, c_full):.3f} ({c_full.sum()} px)", end="")
            assert _iou(c_fast, c_full) >= 0.9, label
        print(f", mean |RGB diff| {mean_abs:.2f}")
        assert mean_abs < 6.0, label  # same scene, same lighting: only small shading differences
    assert cube_views >= 3


@pytest.mark.robosuite
@pytest.mark.parametrize("robot", ROBOTS)
def test_physics_is_identical(env_pairs, robot):
    fast, full = env_pairs[robot]["fast"], env_pairs[robot]["full"]
    m_fast, m_full = fast.unwrapped.sim.model._model, full.unwrapped.sim.model._model
    assert m_fast.mesh_facenum.sum() < m_full.mesh_facenum.sum()  # the fast env really is different
    if robot == "Jaco":  # meshes shared with collision geoms are cloned, not edited
        assert any(m_fast.mesh(i).name.endswith(rendering.CLONE_SUFFIX) for i in range(m_fast.nmesh))
    for field in ("body_mass", "body_inertia", "body_ipos", "body_iquat", "geom_contype", "geom_conaffinity"):
        np.testing.assert_array_equal(getattr(m_fast, field), getattr(m_full, field), err_msg=field)
    # collision geometry, down to the mesh vertices, is the same
    colliding = np.flatnonzero((m_full.geom_contype != 0) | (m_full.geom_conaffinity != 0))
    for field in ("geom_size", "geom_rbound", "geom_aabb", "geom_pos", "geom_quat"):
        np.testing.assert_array_equal(getattr(m_fast, field)[colliding], getattr(m_full, field)[colliding], field)
    for g in colliding[m_full.geom_type[colliding] == 7]:  # mjGEOM_MESH
        verts = []
        for m in (m_fast, m_full):
            mesh = m.geom_dataid[g]
            start, count = m.mesh_vertadr[mesh], m.mesh_vertnum[mesh]
            verts.append(m.mesh_vert[start : start + count])
        np.testing.assert_array_equal(verts[0], verts[1], err_msg=f"mesh of geom {m_full.geom(g).name}")

    # Reach down onto the table next to the cube and close the gripper, with some noise: contact-rich
    # (fingers on the table, then on the cube), so any change to collision geometry shows in the state.
    rng = np.random.default_rng(0)
    for env in (fast, full):
        env.reset(seed=1)
    robot_geoms = _subtree_geoms(full.unwrapped.sim, full.unwrapped.rs_env.robots[0].robot_model.root_body)
    contacts = 0
    for step in range(28):
        action = rng.uniform(-0.3, 0.3, full.action_space.shape)
        action[0] = 0.4
        action[2] = -1.0 if step < 20 else 0.3
        action[-1] = -1.0 if step < 20 else 1.0
        action = action.astype(full.action_space.dtype)
        for env in (fast, full):
            env.step(action)
        d_fast, d_full = fast.unwrapped.sim.data, full.unwrapped.sim.data
        assert np.abs(d_fast.qpos - d_full.qpos).max() == 0.0, f"qpos differs at step {step}"
        assert np.abs(d_fast.qvel - d_full.qvel).max() == 0.0, f"qvel differs at step {step}"
        con = d_full.contact[: d_full.ncon]
        contacts += int(np.isin(con.geom1, robot_geoms).sum() + np.isin(con.geom2, robot_geoms).sum())
    assert contacts > 0  # the robot did touch something


@pytest.mark.robosuite
def test_lift_panda_face_count_and_second_build(env_pairs):
    fast, full = env_pairs["Panda"]["fast"], env_pairs["Panda"]["full"]
    report = fast.unwrapped.rs_env._camvla_render_report
    assert report.faces_after < 0.25 * report.faces_before
    assert report.meshes_failed == 0 and report.materials_unreflected >= 1
    assert report.cache_hits == 0 and report.cache_misses >= report.meshes_decimated  # built in a fresh cache
    # the compiled model agrees with the report
    mf, mF = fast.unwrapped.sim.model._model, full.unwrapped.sim.model._model
    assert mf.mesh_facenum.sum() < 0.3 * mF.mesh_facenum.sum()
    floor = mF.geom("floor").matid
    assert mF.mat_reflectance[floor] > 0 and mf.mat_reflectance[floor] == 0
    # a second build of the same (unedited) model is served from the cache
    model = _TinyModel(ET.tostring(full.unwrapped.rs_env.model.root, encoding="unicode"))
    again = rendering.apply_fast_rendering(model, cache_dir=report.cache_dir)
    assert again.cache_misses == 0 and again.cache_hits >= report.meshes_decimated
    assert (again.meshes_decimated, again.faces_after) == (report.meshes_decimated, report.faces_after)
