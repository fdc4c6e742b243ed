"""Blender side of tests/test_blender.py: import facemesh exports, check positions.

Run by the test as::

    blender --background --factory-startup --python-exit-code 1 \
        --python tests/blender/check_exports.py -- SPEC.json RESULT.json

SPEC.json lists the files and the expected world-space vertex positions
(Blender's Z-up frame, metres) at a few frames::

    {"rate": 90.0,
     "gltf": [{"path": ..., "targets": K, "frames": [k, ...], "expected": [[[x, y, z], ...], ...],
               "tolerance": 1e-6}],
     "caches": [{"obj": ..., "cache": ..., "format": "PC2" | "MDD", "frames": [...], "expected": [...],
                 "tolerance": 1e-6}]}

Frame ``k`` is the k-th sample of the take (scene frame k at the capture
rate).  Any failed check raises, so Blender exits with code 1; RESULT.json
records what was measured.
"""

import json
import sys

import bpy


def _args():
    argv = sys.argv[sys.argv.index("--") + 1:]
    return argv[0], argv[1]


def _reset(rate):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    fps = max(1, round(rate))
    bpy.context.scene.render.fps = fps
    bpy.context.scene.render.fps_base = fps / rate


def _world_positions(obj, frame):
    scene = bpy.context.scene
    scene.frame_set(frame)
    depsgraph = bpy.context.evaluated_depsgraph_get()
    ev = obj.evaluated_get(depsgraph)
    mesh = ev.to_mesh()
    try:
        mw = ev.matrix_world
        return [list(mw @ v.co) for v in mesh.vertices]
    finally:
        ev.to_mesh_clear()


def _compare(got, expected):
    """Largest coordinate difference, metres."""
    if len(got) != len(expected):
        raise AssertionError(f"{len(got)} vertices in Blender, {len(expected)} expected")
    return max(max(abs(a - b) for a, b in zip(g, e)) for g, e in zip(got, expected))


def _new_mesh_object(before):
    new = [o for o in bpy.data.objects if o.name not in before and o.type == "MESH"]
    if len(new) != 1:
        raise AssertionError(f"expected one imported mesh object; got {[o.name for o in new]}")
    return new[0]


def check_gltf(item, rate):
    _reset(rate)
    before = {o.name for o in bpy.data.objects}
    bpy.ops.import_scene.gltf(filepath=item["path"])
    obj = _new_mesh_object(before)
    keys = obj.data.shape_keys
    n_keys = 0 if keys is None else len(keys.key_blocks) - 1  # less the basis
    if n_keys != item["targets"]:
        raise AssertionError(f"{item['path']}: {n_keys} shape keys, expected {item['targets']}")
    if keys.animation_data is None or keys.animation_data.action is None:
        if keys.animation_data and keys.animation_data.nla_tracks:
            keys.animation_data.action = keys.animation_data.nla_tracks[0].strips[0].action
        else:
            raise AssertionError(f"{item['path']}: no shape-key animation was imported")
    errors = [_compare(_world_positions(obj, k), e) for k, e in zip(item["frames"], item["expected"])]
    return {"path": item["path"], "shape_keys": n_keys, "frames": item["frames"], "max_error": max(errors),
            "tolerance": item["tolerance"]}


def _import_obj(path):
    if hasattr(bpy.ops.wm, "obj_import"):
        bpy.ops.wm.obj_import(filepath=path)
    else:  # Blender before 3.2
        bpy.ops.import_scene.obj(filepath=path, split_mode="OFF")


def check_cache(item, rate):
    _reset(rate)
    before = {o.name for o in bpy.data.objects}
    _import_obj(item["obj"])
    obj = _new_mesh_object(before)
    mod = obj.modifiers.new("facemesh cache", "MESH_CACHE")
    mod.cache_format = item["format"]
    mod.filepath = item["cache"]
    errors = [_compare(_world_positions(obj, k), e) for k, e in zip(item["frames"], item["expected"])]
    return {"path": item["cache"], "format": item["format"], "frames": item["frames"], "max_error": max(errors),
            "tolerance": item["tolerance"]}


def main():
    spec_path, result_path = _args()
    with open(spec_path) as fh:
        spec = json.load(fh)
    rate = spec["rate"]
    results = {"blender": bpy.app.version_string, "gltf": [], "caches": []}
    try:
        for item in spec.get("gltf", []):
            results["gltf"].append(check_gltf(item, rate))
        for item in spec.get("caches", []):
            results["caches"].append(check_cache(item, rate))
    finally:
        with open(result_path, "w") as fh:
            json.dump(results, fh, indent=1)
    bad = [r for r in results["gltf"] + results["caches"] if not r["max_error"] <= r["tolerance"]]
    if bad:
        raise AssertionError(f"positions differ by more than the tolerance: {bad}")


main()
