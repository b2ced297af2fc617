"""Offscreen video of a rollout (``mujoco.Renderer``).

:func:`render_video` runs this file as a script (``python -P``) in a subprocess, once per
OpenGL back end (``MUJOCO_GL`` = egl, then osmesa): the back end is fixed when MuJoCo first
makes a GL context, so each try needs a fresh process. The script imports only NumPy and MuJoCo (not
JAX or the package) and writes an MP4 (imageio, else ffmpeg) or a GIF (Pillow).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import mujoco
import numpy as np

NO_ENCODER_EXIT = 3
"""Exit status of the script when it rendered but could only write a GIF."""

CAMERA = dict(lookat=(0.0, 0.0, 0.7), distance=2.6, azimuth=90.0, elevation=-15.0)
"""Free camera that frames both arms and the box (m, deg)."""


def render_frames(xml: str | Path, qpos: np.ndarray, height: int = 360, width: int = 480) -> list[np.ndarray]:
    """RGB frames (height, width, 3) of the cell in ``xml`` at each row of ``qpos``."""
    m = mujoco.MjModel.from_xml_path(str(xml))
    d = mujoco.MjData(m)
    r = mujoco.Renderer(m, height, width)
    cam = mujoco.MjvCamera()
    cam.lookat[:] = CAMERA["lookat"]
    cam.distance, cam.azimuth, cam.elevation = CAMERA["distance"], CAMERA["azimuth"], CAMERA["elevation"]
    frames = []
    for q in qpos:
        d.qpos[:] = q
        mujoco.mj_forward(m, d)
        r.update_scene(d, camera=cam)
        frames.append(r.render().copy())
    return frames


def write_gif(frames: list[np.ndarray], path: str | Path, fps: float) -> None:
    """An animated GIF of ``frames`` (needs Pillow)."""
    from PIL import Image

    ims = [Image.fromarray(f) for f in frames]
    ims[0].save(path, save_all=True, append_images=ims[1:], duration=int(1000 / fps), loop=0)


def write_video(frames: list[np.ndarray], out: str, fps: float) -> tuple[bool, str]:
    """Write ``out``: a GIF if it ends in .gif, else an MP4 with imageio or ffmpeg; with no
    encoder, a GIF beside it. Returns (written as asked, path written or why not)."""
    if out.lower().endswith(".gif"):
        write_gif(frames, out, fps)
        return True, out
    try:
        import imageio.v2 as iio

        iio.mimsave(out, frames, fps=fps)
        return True, out
    except Exception as e:  # noqa: BLE001 (any imageio failure falls through to ffmpeg)
        err = f"imageio: {e}"
    if shutil.which("ffmpeg"):
        h, w = frames[0].shape[:2]
        p = subprocess.Popen(["ffmpeg", "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt",
                              "rgb24", "-s", f"{w}x{h}", "-r", str(fps), "-i", "-", "-pix_fmt",
                              "yuv420p", out], stdin=subprocess.PIPE)
        p.communicate(np.stack(frames).tobytes())
        if p.returncode == 0:
            return True, out
    gif = out.rsplit(".", 1)[0] + ".gif"
    write_gif(frames, gif, fps)
    return False, f"{gif} {err}"


def render_video(res, out: str | Path, fps: float = 30.0) -> tuple[bool, str]:
    """Render the rollout ``res`` (a :class:`jaxgrasp.sim.records.RolloutResult` with its
    qpos history) offscreen, trying MUJOCO_GL = egl, then osmesa, each in a subprocess;
    returns (success, message)."""
    from jaxgrasp.sim.config import RolloutConfig
    from jaxgrasp.sim.scene import scene_xml

    if res.qpos is None:
        return False, "no qpos history (run rollout(..., keep_qpos=True))"
    cfg = RolloutConfig()
    every = max(1, int(round(1.0 / (fps * cfg.dt))))
    with tempfile.TemporaryDirectory() as tmp:
        xml = Path(tmp) / "cell.xml"
        xml.write_text(scene_xml(res.scn, res.mu_true, cfg=cfg.scene))
        npz = Path(tmp) / "qpos.npz"
        np.savez(npz, qpos=res.qpos[::every])
        errors = []
        for backend in ("egl", "osmesa"):
            env = dict(os.environ, MUJOCO_GL=backend, PYOPENGL_PLATFORM=backend)
            p = subprocess.run([sys.executable, "-P", __file__, str(xml), str(npz), str(out),
                                str(1.0 / (every * cfg.dt))], env=env, capture_output=True,
                               text=True, timeout=600)
            if p.returncode == 0 and Path(out).exists():
                return True, f"video written with MUJOCO_GL={backend}: {out}"
            if p.returncode == NO_ENCODER_EXIT and "NOENCODER" in p.stdout:
                gif = p.stdout.split("NOENCODER", 1)[1].split()[0]
                return False, (f"rendered with MUJOCO_GL={backend}, but no MP4 encoder here "
                               f"(neither imageio nor ffmpeg is installed): wrote {gif} instead")
            errors.append(f"{backend}: {(p.stderr or p.stdout).strip().splitlines()[-1:]}")
    return False, "no OpenGL backend for mujoco.Renderer on this machine (" + "; ".join(errors) + ")"


def _main(argv: list[str]) -> int:
    """Script entry: XML NPZ OUT FPS -> exit 0 (written), NO_ENCODER_EXIT (GIF instead)."""
    xml, npz, out, fps = argv[0], argv[1], argv[2], float(argv[3])
    ok, what = write_video(render_frames(xml, np.load(npz)["qpos"]), out, fps)
    if ok:
        print("written", what)
        return 0
    print("NOENCODER", what)
    return NO_ENCODER_EXIT


__all__ = ["render_frames", "write_gif", "write_video", "render_video"]

if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))
