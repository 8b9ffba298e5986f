"""The peer of `genflow bench sim`'s render rows: MuJoCo's own Python
renderer (`mujoco.Renderer`, EGL) on the same scene file and camera.

For each size, one physics step plus one RGB frame per iteration, timed
after a warm-up frame, as `genflow bench sim` times its own.

    python3 -m venv /tmp/rvenv && /tmp/rvenv/bin/pip install mujoco==3.17.0 numpy
    MUJOCO_GL=egl /tmp/rvenv/bin/python scripts/render_reference.py \
        --xml .deps/metaworld/assets/sawyer_xyz/sawyer_assembly_peg.xml --camera corner

Prints one JSON object: frames/s per size (RGB), and with depth and
segmentation at the first size. `--shadow-size` and `--samples` set the
same knobs as genflow's `collect.render`. Optional, never part of the test
command.
"""
import argparse
import json
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")
import mujoco  # noqa: E402


def rate(model, data, size, camera, seconds, depth_seg=False, reflections=True):
    r = mujoco.Renderer(model, size, size)

    def update():
        r.update_scene(data, camera=camera)
        if not reflections:
            r.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0

    update()
    r.render()
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds or n < 3:
        mujoco.mj_step(model, data)
        update()
        r.render()
        if depth_seg:
            r.enable_depth_rendering()
            r.render()
            r.disable_depth_rendering()
            r.enable_segmentation_rendering()
            r.render()
            r.disable_segmentation_rendering()
        n += 1
    out = n / (time.perf_counter() - t0)
    r.close()
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--xml", required=True)
    ap.add_argument("--camera", default="corner")
    ap.add_argument("--sizes", default="128,480")
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--shadow-size", type=int, help="shadow map texels (default: the model's)")
    ap.add_argument("--samples", type=int, help="offscreen multisamples (default: the model's)")
    ap.add_argument("--no-reflections", action="store_true", help="turn the scene's reflections off")
    a = ap.parse_args()
    model = mujoco.MjModel.from_xml_path(a.xml)
    if a.shadow_size is not None:
        model.vis.quality.shadowsize = a.shadow_size
    if a.samples is not None:
        model.vis.quality.offsamples = a.samples
    model.vis.global_.offwidth = max(model.vis.global_.offwidth, 640)
    model.vis.global_.offheight = max(model.vis.global_.offheight, 640)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    sizes = [int(s) for s in a.sizes.split(",")]
    refl = not a.no_reflections
    rows = {f"rgb_fps_{s}": rate(model, data, s, a.camera, a.seconds, reflections=refl) for s in sizes}
    rows[f"rgb_depth_seg_fps_{sizes[0]}"] = rate(model, data, sizes[0], a.camera, a.seconds, depth_seg=True, reflections=refl)
    quality = {"shadow_size": int(model.vis.quality.shadowsize), "samples": int(model.vis.quality.offsamples), "reflections": refl}
    print(json.dumps({"xml": a.xml, "camera": a.camera, "mujoco": mujoco.__version__, **quality, **rows}))


if __name__ == "__main__":
    main()
