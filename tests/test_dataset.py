"""The dataset generator: complete samples only, resumable after SIGKILL, same data as an
uninterrupted run, and careful with existing folders."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from gentlegrasp.dataset import (
    SAMPLE_FILES,
    GenerateArgs,
    export_aligned,
    generate,
    iter_samples,
    load_sample,
    scene_seed,
)
from gentlegrasp.errors import UserError

ARGS = [
    "--backend",
    "pybullet",
    "--split",
    "train",
    "--size",
    "48",
    "--mode",
    "mixed",
    "--items-per-scene",
    "2",
]


def _env(site: Path | None = None) -> dict[str, str]:
    """The subprocess environment: this checkout's code first (PYTHONPATH is inherited), plus a
    folder with a ``sitecustomize.py`` that patches the generator, when given."""
    env = dict(os.environ)
    if site is not None:
        env["PYTHONPATH"] = os.pathsep.join(
            [str(site)] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]
        )
    return env


def _gen(
    out: Path, scenes: int, *extra: str, site: Path | None = None, log: Path | None = None
) -> subprocess.Popen:
    """Start ``gentlegrasp generate`` on ARGS; output goes to ``log`` (a file, never an unread
    pipe that could fill up and block the child)."""
    cmd = [
        sys.executable,
        "-m",
        "gentlegrasp.cli",
        "generate",
        *ARGS,
        "--scenes",
        str(scenes),
        "--out",
        str(out),
        "--no-progress",
        *extra,
    ]
    log = log or out.with_name(out.name + ".log")
    with open(log, "wb") as f:
        return subprocess.Popen(cmd, stdout=f, stderr=subprocess.STDOUT, env=_env(site))


def _tree(root: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()
    }


#: a sitecustomize that SIGKILLs the generating process while it writes sample 3: its five
#: PNGs are in the temporary folder, meta.json is not; so the kill lands mid-sample every time
KILL_AT_SAMPLE_3 = """
import os, signal
from pathlib import Path
import gentlegrasp.dataset as d
_orig = d._write_new
def _write(path, data):
    p = Path(path)
    if p.name == "meta.json" and p.parent.name.startswith(".tmp-000003-"):
        os.kill(os.getpid(), signal.SIGKILL)
    _orig(path, data)
d._write_new = _write
"""


def test_sigkill_mid_sample_then_rerun_gives_the_uninterrupted_dataset(tmp_path):
    n = 6
    ref, cut, site = tmp_path / "ref", tmp_path / "cut", tmp_path / "site"
    site.mkdir()
    (site / "sitecustomize.py").write_text(KILL_AT_SAMPLE_3)
    assert _gen(ref, n).wait(timeout=300) == 0
    proc = _gen(cut, n, site=site)
    assert proc.wait(timeout=300) == -signal.SIGKILL
    samples = cut / "samples"
    assert sorted(d.name for d in samples.glob("[0-9]*")) == ["000000", "000001", "000002"]
    for d in samples.glob("[0-9]*"):  # whatever survived a SIGKILL is complete
        assert all((d / f).is_file() for f in SAMPLE_FILES)
    (partial,) = samples.glob(".tmp-000003-*")  # the half-written sample is not visible
    assert (partial / "rgb.png").is_file() and not (partial / "meta.json").exists()
    assert [d.name for d in iter_samples(cut)] == ["000000", "000001", "000002"]
    assert _gen(cut, n, "--workers", "2", log=tmp_path / "resume.log").wait(timeout=300) == 0
    assert "Traceback" not in (tmp_path / "resume.log").read_text()  # workers exit quietly
    a, b = _tree(ref), _tree(cut)
    assert sorted(a) == sorted(b)
    assert not any(".tmp" in k for k in b)
    for k in a:
        assert a[k] == b[k], f"{k} differs after resume"


def _proc_stat(pid: int) -> tuple[str, int, str] | None:
    """(state, parent pid, start time) of a live process from /proc, None when gone."""
    try:
        raw = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = raw[raw.rindex(")") + 2 :].split()
    return fields[0], int(fields[1]), fields[19]


def _descendants(pid: int) -> dict[int, str]:
    """Live (non-zombie) descendants of ``pid``: {pid: start time}."""
    children: dict[int, list[int]] = {}
    starts: dict[int, str] = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit() and (st := _proc_stat(int(d.name))) and st[0] != "Z":
            children.setdefault(st[1], []).append(int(d.name))
            starts[int(d.name)] = st[2]
    out, todo = {}, [pid]
    while todo:
        for c in children.get(todo.pop(), []):
            out[c] = starts[c]
            todo.append(c)
    return out


def _alive(procs: dict[int, str]) -> list[int]:
    """Those of ``procs`` that still run (same start time: not a reused pid; not a zombie)."""
    return [p for p, t in procs.items() if (st := _proc_stat(p)) and st[0] != "Z" and st[2] == t]


#: a sitecustomize that makes prctl unavailable, so only the watchdog thread is left
NO_PRCTL = """
import ctypes
def _no_cdll(*a, **k):
    raise OSError("no prctl in this test")
ctypes.CDLL = _no_cdll
"""


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux /proc")
@pytest.mark.parametrize("how", ["prctl", "watchdog"])
def test_sigkilled_parent_takes_its_workers_and_resource_tracker_along(tmp_path, how):
    out, site = tmp_path / "d", None
    if how == "watchdog":
        site = tmp_path / "site"
        site.mkdir()
        (site / "sitecustomize.py").write_text(NO_PRCTL)
    proc = _gen(out, 400, "--workers", "2", "--size", "32", site=site)
    kids: dict[int, str] = {}
    try:
        deadline = time.time() + 120
        # 2 workers + the resource tracker, and the workers are working (a sample is done)
        while time.time() < deadline and proc.poll() is None:
            kids = _descendants(proc.pid)
            if len(kids) >= 3 and any((out / "samples").glob("[0-9]*")):
                break
            time.sleep(0.05)
        assert proc.poll() is None and len(kids) >= 3, (kids, proc.poll())
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
        deadline = time.time() + 10
        while time.time() < deadline and _alive(kids):
            time.sleep(0.1)
        assert _alive(kids) == [], "worker or resource tracker outlived the killed parent"
    finally:
        for pid in _alive(kids):  # the processes this test started, by id
            os.kill(pid, signal.SIGKILL)
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_resume_identity_covers_every_generating_argument(tmp_path):
    """A folder made with some arguments refuses a command that differs in any one of them (the
    stored identity is written out by hand here, not by the code under test), and accepts more
    scenes of the same arguments."""
    import json

    out = tmp_path / "d"
    base = dict(backend="pybullet", split="train", seed=0, size=32, mode="table")
    generate(GenerateArgs(scenes=1, items_per_scene=1, **base), out, progress=False)
    stored = json.loads((out / "dataset.json").read_text())["args"]
    assert stored == {
        "backend": "pybullet",
        "split": "train",
        "seed": 0,
        "size": 32,
        "mode": "table",
        "items_per_scene": 1,
        "backend_options": {},
        "height": None,
    }
    changes = [
        ("backend", dict(backend="mujoco"), '"pybullet"', '"mujoco"'),
        ("split", dict(split="unknown"), '"train"', '"unknown"'),
        ("seed", dict(seed=5), "0", "5"),
        ("size", dict(size=40), "32", "40"),
        ("mode", dict(mode="bin"), '"table"', '"bin"'),
        ("items_per_scene", dict(items_per_scene=2), "1", "2"),
        ("height", dict(height=24), "null", "24"),
        (
            "backend_options",
            dict(backend_options=(("settle_steps", 50),)),
            "{}",
            '{"settle_steps": 50}',
        ),
    ]
    for key, change, was, asked in changes:
        kw = {**base, "items_per_scene": 1, **change}
        with pytest.raises(UserError) as e:
            generate(GenerateArgs(scenes=1, **kw), out, progress=False)
        named = {"height": "height", "backend_options": "backend_options"}.get(key)
        named = named or "--" + key.replace("_", "-")  # the command-line option
        # the values as the file writes them (JSON, review 41 D4); another backend does not
        # bring MuJoCo's lighting revision in (a pybullet folder has none to compare)
        assert f"other arguments ({named}: folder has {was}, command asks {asked})" in str(e.value)
        assert "version" not in str(e.value)
    assert sorted(p.name for p in (out / "samples").iterdir()) == ["000000"]
    info = generate(GenerateArgs(scenes=2, items_per_scene=1, **base), out, progress=False)
    assert info["scenes"] == 2 and [d.name for d in iter_samples(out)] == ["000000", "000001"]


def test_sample_content(tmp_path):
    out = tmp_path / "d"
    info = generate(
        GenerateArgs("pybullet", "unknown", 2, seed=3, size=48, mode="table"), out, progress=False
    )
    assert info["format"] == "gentlegrasp.dataset/1" and info["intrinsics"]["width"] == 48
    samples = list(iter_samples(out))
    assert [s.name for s in samples] == ["000000", "000001"]
    s = load_sample(samples[0])
    assert s["rgb"].shape == (48, 48, 3) and s["rgb"].dtype == np.uint8
    items = s["segmentation"] > 0
    assert items.any()
    # stiffness is on items only, in the 10 tones; depth is metres with the item nearer than the table
    st = s["stiffness"][items]
    assert st.min() > 0 and np.all(s["stiffness"][~items] == 0)
    tones = np.round(st * 255)
    assert np.all(np.isin(tones, np.round(np.arange(1, 11) / 10 * 255)))
    assert np.nanmedian(s["depth"][items]) < np.nanmedian(s["depth"][~items])
    meta = s["meta"]
    assert meta["seed"] == scene_seed(3, 0) and meta["items"][0]["name"] in (
        "flask_bottle",
        "lotion_bottle",
        "vitamin_bottle",
        "big_water_bottle",
        "gift_box",
        "snack_box",
        "soap_box",
    )
    a = export_aligned(out, input="depth")
    from gentlegrasp.io import read_png

    ab = read_png(a / "000000.png")
    assert ab.shape == (48, 96, 3)
    assert np.array_equal(ab[:, 48:, 0], (s["stiffness"] * 255).round().astype(np.uint8))


def test_refuses_foreign_and_mismatched_folders(tmp_path):
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    with pytest.raises(UserError, match="refusing to write into a folder with foreign files"):
        generate(GenerateArgs("pybullet", "train", 1, size=32), foreign, progress=False)
    assert (foreign / "notes.txt").read_text() == "mine"
    out = tmp_path / "d"
    generate(GenerateArgs("pybullet", "train", 1, size=32, mode="table"), out, progress=False)
    with pytest.raises(
        UserError, match=r"other arguments \(--seed: folder has 0, command asks 5\)"
    ):
        generate(
            GenerateArgs("pybullet", "train", 1, seed=5, size=32, mode="table"), out, progress=False
        )
    (out / "extra.bin").write_bytes(b"x")
    with pytest.raises(UserError, match="foreign files next to the dataset: extra.bin"):
        generate(GenerateArgs("pybullet", "train", 2, size=32, mode="table"), out, progress=False)


@pytest.mark.parametrize(
    "kw, msg",
    [
        (dict(scenes=0), "--scenes: expected 1-1000000, got 0"),
        (dict(backend="bulletpy"), "unknown backend 'bulletpy'; did you mean 'pybullet'"),
        (dict(size=4), "--size: expected 16-2048"),
    ],
)
def test_bad_arguments(tmp_path, kw, msg):
    args = dict(backend="pybullet", split="train", scenes=1, size=32)
    args.update(kw)
    with pytest.raises(UserError) as e:
        generate(GenerateArgs(**args), tmp_path / "x", progress=False)
    assert msg in str(e.value)


def test_cli_reports_user_errors_with_status_2(tmp_path):
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "gentlegrasp.cli",
            "generate",
            "--backend",
            "nope",
            "--scenes",
            "1",
            "--out",
            str(tmp_path / "o"),
        ],
        capture_output=True,
        text=True,
        env={**os.environ},
        timeout=120,
    )
    assert (
        r.returncode == 2 and "unknown backend 'nope'" in r.stderr and "Traceback" not in r.stderr
    )


def test_png_conversions_equal_the_plain_formulas():
    """mm_u16 and stiffness_u8 give clip(round(nan_to_num(x) * scale), 0, top) exactly, for
    float32 and float64 input with NaN, infinities, negatives, halves and overflow."""
    from gentlegrasp.dataset import mm_u16, stiffness_u8

    rng = np.random.default_rng(0)
    for dtype in (np.float32, np.float64):
        d = (rng.random((20, 30)) * 70).astype(dtype)
        d.flat[:8] = (np.nan, np.inf, -np.inf, -0.3, 0.0005, 0.0015, 65.5354, 70.0)
        with np.errstate(over="ignore"):  # nan_to_num's largest float times 1000
            ref = np.clip(np.round(np.nan_to_num(d, nan=0.0) * 1000.0), 0, 65535)
        assert np.array_equal(mm_u16(d), ref.astype(np.uint16))
        s = rng.random((20, 30)).astype(dtype)
        s.flat[:6] = (np.nan, 0.5 / 255, 1.5 / 255, 1.0, 1.2, -0.1)
        ref = np.clip(np.round(np.nan_to_num(s, nan=0.0) * 255.0), 0, 255).astype(np.uint8)
        assert np.array_equal(stiffness_u8(s), ref)


def test_items_are_drawn_without_replacement_while_the_list_allows():
    """``generate --items``: each scene's ``n`` names come from the list without replacement
    when ``n`` <= its length (review 24 D8), so 3 of 3 names is the list itself in some order
    and 3 of 5 are distinct; beyond the list's length names repeat, all from the list."""
    from gentlegrasp.dataset import scene_spec_for
    from gentlegrasp.world import item_names
    from gentlegrasp.world.scene import resolve_items

    names = tuple(item_names("train")[:5])
    three = GenerateArgs(backend="x", split="train", scenes=1, items_per_scene=3, items=names[:3])
    for seed in range(30):
        spec = scene_spec_for(three, seed)
        # the scene holds exactly these names (its items, not a draw from the split)
        held = resolve_items(spec, np.random.default_rng(seed))
        assert sorted(held) == sorted(names[:3]), (seed, held)
    for mode in ("bin", "mixed"):
        five = GenerateArgs(
            backend="x", split="train", scenes=1, mode=mode, items_per_scene=3, items=names
        )
        for seed in range(30):
            spec = scene_spec_for(five, seed)
            assert len(spec.items) == spec.num_items and set(spec.items) <= set(names)
            assert len(set(spec.items)) == spec.num_items, (mode, seed, spec.items)
    two = GenerateArgs(backend="x", split="train", scenes=1, items_per_scene=4, items=names[:2])
    for seed in range(10):
        spec = scene_spec_for(two, seed)
        assert len(spec.items) == 4 and set(spec.items) <= set(names[:2])


def test_every_identity_key_with_an_option_is_named_by_it():
    """dataset.ARG_OPTIONS against generate's own click parameters: every key that has a
    command-line option is named by that option in a refused resume, the revisions of the code
    (VERSION_KEYS, no option) in words, the others by the key."""
    from gentlegrasp.cli import cli
    from gentlegrasp.dataset import ARG_OPTIONS, VERSION_KEYS

    cmd = cli.commands["generate"]
    flags = {o for p in cmd.params for o in p.opts if o.startswith("--")}
    args = GenerateArgs(backend="mujoco", split="train", scenes=1, items=("a",), profile="fast")
    keys = set(args.identity())
    assert set(ARG_OPTIONS) <= keys and set(VERSION_KEYS) <= keys
    assert not set(ARG_OPTIONS) & set(VERSION_KEYS)
    assert VERSION_KEYS["fast_profile"][0] == "the fast profile's version"
    assert VERSION_KEYS["mjcf_lighting"][0] == "the MuJoCo lighting revision"
    for key in keys:
        if key in ARG_OPTIONS:
            assert ARG_OPTIONS[key] == "--" + key.replace("_", "-") and ARG_OPTIONS[key] in flags
        else:  # a revision of the code or an argument of the Python API only
            assert "--" + key.replace("_", "-") not in flags, key


def _made_by(out: Path, args: GenerateArgs, **stored) -> Path:
    """A dataset folder whose dataset.json records ``args`` with ``stored`` over them (a value
    of None: the key is absent), as a gentlegrasp of another revision would have left it."""
    import json

    recorded = {**args.identity(), **stored}
    recorded = {k: v for k, v in recorded.items() if v is not None or k not in stored}
    (out / "samples").mkdir(parents=True)
    info = {"format": "gentlegrasp.dataset/1", "args": recorded, "scenes": 0}
    (out / "dataset.json").write_text(json.dumps(info))
    return out


def _refusal(capsys, out: Path, *argv: str) -> str:
    from gentlegrasp.cli import main

    with pytest.raises(SystemExit) as e:
        main(
            ["generate", "--scenes", "1", "--size", "32", "--no-progress", "--out", str(out), *argv]
        )
    err = capsys.readouterr().err
    assert e.value.code == 2, err
    assert err.startswith("error: ") and err.count("\n") == 1 and "Traceback" not in err, err
    return err[len("error: ") : -1]


def test_a_folder_of_another_gentlegrasp_version_says_so(tmp_path, capsys):
    """Review 41 D4: a folder made by another revision of the code (a key no option sets) was
    refused as "made with other arguments" with Python reprs (None) and only "use another
    --out". It gets a sentence of its own: which revision, both values as JSON (none where the
    key is absent), what would differ, and both ways out (as docs/mujoco.md advises)."""
    mj = GenerateArgs(backend="mujoco", split="train", scenes=1, size=32)
    fast = GenerateArgs(backend="mujoco", split="train", scenes=1, size=32, profile="fast")
    out = _made_by(tmp_path / "lit", mj, mjcf_lighting=None)
    assert _refusal(capsys, out, "--backend", "mujoco") == (
        f"{out}: was made by another gentlegrasp version (the MuJoCo lighting revision: folder "
        "none, this version 2, so its RGB would differ); finish it with the gentlegrasp that "
        "began it, or use another --out"
    )
    out = _made_by(tmp_path / "lit1", mj, mjcf_lighting=1)
    assert "(the MuJoCo lighting revision: folder 1, this version 2, so its RGB" in _refusal(
        capsys, out, "--backend", "mujoco"
    )
    out = _made_by(tmp_path / "fast", fast, fast_profile=None, mjcf_lighting="2")
    assert _refusal(capsys, out, "--backend", "mujoco", "--profile", "fast") == (
        f"{out}: was made by another gentlegrasp version (the fast profile's version: folder "
        'none, this version 2, so its piles would differ; the MuJoCo lighting revision: folder "2", '
        "this version 2, so its RGB would differ); finish it with the gentlegrasp that began it, "
        "or use another --out"
    )


def test_other_arguments_and_another_version_are_both_said(tmp_path, capsys):
    """Review 41 D4: when an option and a revision of the code both differ, the refusal names
    both; a revision recorded under another backend or profile is left out (a pybullet folder
    has no MuJoCo lighting, a default one no fast profile's version)."""
    mj = GenerateArgs(backend="mujoco", split="train", scenes=1, size=32, seed=3)
    out = _made_by(tmp_path / "both", mj, mjcf_lighting=None)
    assert _refusal(capsys, out, "--backend", "mujoco", "--seed", "4") == (
        f"{out}: holds a dataset made with other arguments (--seed: folder has 3, command asks "
        "4) and by another gentlegrasp version (the MuJoCo lighting revision: folder none, this "
        "version 2, so its RGB would differ); finish it with the gentlegrasp that began it and "
        "the folder's arguments, or use another --out"
    )
    pb = GenerateArgs(backend="pybullet", split="train", scenes=1, size=32)
    out = _made_by(tmp_path / "pb", pb)
    assert _refusal(capsys, out, "--backend", "mujoco") == (
        f'{out}: holds a dataset made with other arguments (--backend: folder has "pybullet", '
        'command asks "mujoco"); use another --out'
    )
    out = _made_by(tmp_path / "default", mj, mjcf_lighting=None)
    err = _refusal(capsys, out, "--backend", "mujoco", "--seed", "3", "--profile", "fast")
    assert err.startswith(
        f'{out}: holds a dataset made with other arguments (--profile: folder has "default", '
        'command asks "fast") and by another gentlegrasp version (the MuJoCo lighting revision:'
    )
    assert "fast profile's version" not in err


def test_a_folder_made_with_items_is_not_resumed_without_them(tmp_path, capsys):
    """identity() leaves ``items`` out when none are given (so older datasets keep theirs),
    and the check compared the command's keys only: a folder made with --items resumed
    without it, its next scenes drawn from the whole split."""
    from gentlegrasp.world import item_names

    names = tuple(item_names("train")[:2])
    made = GenerateArgs(backend="pybullet", split="train", scenes=1, size=32, items=names)
    out = _made_by(tmp_path / "items", made)
    assert _refusal(capsys, out, "--backend", "pybullet") == (
        f"{out}: holds a dataset made with other arguments (--items: folder has "
        f'["{names[0]}", "{names[1]}"], command asks none); use another --out'
    )
