"""Where ``gentlegrasp generate`` spends its CPU time, phase by phase (CPU ms per sample).

    python benchmarks/profile_generate.py --backend mujoco --scenes 60
    python benchmarks/profile_generate.py --backend mujoco --scenes 60 --profile fast

Wraps the generator's phases with CPU-time counters (``time.process_time``: every thread of
the process, so Mesa's render threads count; other jobs on a shared machine do not) and runs
``generate`` of ``--scenes`` bin scenes of 4 items at 256 x 256 after one warm-up scene. The
phases nest: ``reset`` = ``build`` + ``settle`` + ``redrop``; ``render (GL)`` includes
``render context``; ``sample`` is everything. MuJoCo-only rows stay empty for PyBullet.
Set OMP_NUM_THREADS=1 and pin with ``taskset -c N`` for a per-core figure; leave
LP_NUM_THREADS unset (``generate`` sets 0: Mesa rasterises in the calling thread).
"""

from __future__ import annotations

import argparse
import collections
import functools
import sys
import tempfile
import time
import types
from pathlib import Path
from typing import Any

T: dict[str, float] = collections.defaultdict(float)


def _wrap(owner: Any, name: str, label: str) -> None:
    f = getattr(owner, name)

    @functools.wraps(f)
    def timed(*a: Any, **k: Any) -> Any:
        t = time.process_time()
        try:
            return f(*a, **k)
        finally:
            T[label] += time.process_time() - t

    setattr(owner, name, timed)


def _instrument(backend: str) -> None:
    # profiling-only hook: times private phases of the generator and backends by patching them
    # in their own modules (no public name on purpose: their split is what is measured)
    import gentlegrasp.dataset as ds
    import gentlegrasp.world.camera as cam
    import gentlegrasp.world.simbase as sb

    _wrap(ds, "_make_sample", "sample")
    _wrap(ds, "_write_sample", "write files")
    _wrap(sb.SimBackend, "reset", "reset")
    _wrap(sb.SimBackend, "_redrop_strays", "redrop (settles again)")
    _wrap(sb.SimBackend, "observation_pose", "observation pose (IK)")
    _wrap(sb.SimBackend, "state", "state")
    _wrap(sb, "stiffness_image", "ground-truth stiffness")
    _wrap(cam, "apply_depth_noise", "depth noise")
    if backend == "mujoco":
        import mujoco

        import gentlegrasp_mujoco._backend as mb
        import gentlegrasp_mujoco._render as mr

        # MjModel's static constructor cannot be patched on the class: give the backend a
        # module whose MjModel times it
        proxy = types.ModuleType("mujoco")
        proxy.__dict__.update(mujoco.__dict__)

        def from_xml_string(xml: str, *a: Any) -> Any:
            t = time.process_time()
            try:
                return mujoco.MjModel.from_xml_string(xml, *a)
            finally:
                T["build: MJCF compile"] += time.process_time() - t

        proxy.MjModel = types.SimpleNamespace(from_xml_string=from_xml_string)
        mb.mujoco = proxy
        _wrap(mb, "scene_mjcf", "build: MJCF text")
        _wrap(mb.MuJoCoBackend, "_build", "build")
        _wrap(mr.OffscreenRenderer, "bind", "build: renderer bind")
        _wrap(mb.MuJoCoBackend, "_settle", "settle")
        _wrap(mb.MuJoCoBackend, "_render", "render (GL)")
        _wrap(mr.OffscreenRenderer, "_ensure", "render context")
    else:
        import gentlegrasp_pybullet._backend as pb

        _wrap(pb.PyBulletBackend, "_build", "build")
        _wrap(pb.PyBulletBackend, "_settle", "settle")
        _wrap(pb.PyBulletBackend, "_render", "render (GL)")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--backend", default="mujoco", choices=["mujoco", "pybullet"])
    ap.add_argument("--scenes", type=int, default=60)
    ap.add_argument("--size", type=int, default=256)
    ap.add_argument("--profile", default="default", choices=["default", "fast"])
    a = ap.parse_args(argv)
    if a.scenes < 1:
        ap.error("--scenes must be >= 1")
    from gentlegrasp.dataset import GenerateArgs, generate

    _instrument(a.backend)
    with tempfile.TemporaryDirectory(prefix="gg-prof-") as tmp:
        kw = {"split": "train", "size": a.size, "profile": a.profile}
        warm = GenerateArgs(backend=a.backend, scenes=1, seed=99, **kw)
        generate(warm, Path(tmp) / "warm", progress=False)
        T.clear()
        args = GenerateArgs(backend=a.backend, scenes=a.scenes, seed=0, **kw)
        c = time.process_time()
        generate(args, Path(tmp) / "ds", progress=False)
        c = time.process_time() - c
    import gentlegrasp

    print(
        f"{a.backend} {a.size}x{a.size}, {a.scenes} bin scenes, profile {a.profile}, "
        f"code {gentlegrasp.__file__}"
    )
    print(f"  {'all (generate)':28s} {1e3 * c / a.scenes:7.1f} CPU ms/sample")
    for k in sorted(T, key=lambda k: -T[k]):
        print(f"  {k:28s} {1e3 * T[k] / a.scenes:7.1f}")
    return 0


if __name__ == "__main__":
    from gentlegrasp.errors import UserError

    try:
        sys.exit(main())
    except UserError as e:  # e.g. --profile fast with --backend pybullet: one line, no traceback
        print(f"profile_generate.py: error: {e}", file=sys.stderr)
        sys.exit(2)
