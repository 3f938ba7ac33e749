"""Fuzz: 340 seeded mutations of real records through the command line.

Bases: the three bundled samples (`data/*/record.json`, photos at full size)
and a tiny synthetic lab scene (`sagjax.synth`, 455 x 354 px). Each mutant is
one seeded change to one base: a wrong type, NaN or infinity, an absurd
magnitude (x1e-6, x1e3, x1e6, negative, zero), a missing field, an unknown or
misspelt field, an odd image file (empty, truncated JPEG, text, 1 x 1, a
header claiming 30000 x 30000 px, wrong size, a folder, damaged pixels), an
odd camera file (missing keys, wrong size, zero focal length, not JSON, a
list, damaged YAML, binary), ends outside the image or identical, a record
that is not a JSON object, and small valid perturbations.

Every mutant runs through `sagjax.cli.main(["measure", ..., "--json"])` in
this process, and a handful again in a subprocess. For each: no traceback and
no "internal error"; exactly one JSON object on stdout, naming the record;
exit code 0 for "ok" and 1 otherwise (never anything else); a mutant that
breaks a hard limit of `sagjax._record.LIMITS` (or is malformed) gets status
"error", never "ok"; a valid mutant is measured (any status but "error"); an
unknown field is named in a warning on stderr and in the JSON.

Speed: most mutants are refused at validation (milliseconds). Those measured
use `--uncertainty none`: the tiny scene with the default refine method (one
compilation, then ~50 ms each) and the bundled samples with `--method paper`
(~0.3 s each at full size). Of the ~75 valid mutants of the bundled samples
only a seeded sample of `MAX_MEASURED_SAMPLE_MUTANTS` is measured; the others
are validated only (`load_record` and `check_geometry`, the checks that run
before the estimator). The one compilation of the refine method (~16 s on an
idle 2-core machine) dominates; the test takes about 35 s there.
"""

from __future__ import annotations

import contextlib
import copy
import io
import json
import math
import os
import re
import struct
import subprocess
import sys
import zlib
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pytest

from sagjax import cli, synth
from sagjax._record import KNOWN_FIELDS, LIMITS, check_geometry, load_record

N_MUTANTS = 340
SEED = 11
MAX_MEASURED_SAMPLE_MUTANTS = 12
ROOT = Path(__file__).resolve().parents[1]
STATUSES = {
    "ok",
    "no_evidence",
    "partial_evidence",
    "ambiguous",
    "at_grid_edge",
    "span_too_short",
    "uncertainty_unreliable",
}


@dataclass
class Base:
    name: str
    record: dict  # image as an absolute path, camera inline
    size: tuple[int, int]  # (W, H) of the photo
    method: str  # how its measured mutants are measured
    photo: Path


@dataclass
class Mutant:
    base: Base
    kind: str
    what: str  # a human description, for failure messages
    text: str  # the record file's content
    refuse: bool | None  # True: must be "error"; False: must be measured; None: no claim
    warn_field: str | None = None  # an unknown field that must be warned about
    suggest: str | None = None  # the known field the warning must suggest


# ----------------------------------------------------------------------------
# Bases and odd files.


@pytest.fixture(scope="module")
def work(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("fuzz")


@pytest.fixture(scope="module")
def bases(work) -> list[Base]:
    out = []
    for rec_path in sorted(ROOT.glob("data/*/record.json")):
        rec = json.loads(rec_path.read_text())
        photo = rec_path.parent / rec["image"]
        rec["image"] = str(photo)
        size = (rec["camera"]["width"], rec["camera"]["height"])
        out.append(Base(rec_path.parent.name, rec, size, "paper", photo))
    # A tiny lab scene: a measurement with the default refine method is fast.
    view = next(v for v in synth.paper_table_views(image_scale=0.08) if v.table != 3)
    scene = synth.render(view.spec, seed=1)
    path = synth.write_scene(scene, work / "tiny", "tiny")
    rec = json.loads(path.read_text())
    photo = path.parent / rec["image"]
    rec["image"] = str(photo)
    size = (rec["camera"]["width"], rec["camera"]["height"])
    assert size[0] < 600, size
    out.append(Base("tiny", rec, size, "refine", photo))
    return out


def _png_chunk(kind: bytes, data: bytes) -> bytes:
    return (
        struct.pack(">I", len(data))
        + kind
        + data
        + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)
    )


def _odd_images(folder: Path, tiny: Base) -> dict[str, tuple[Path, bool | None]]:
    """name -> (path, must be refused)."""
    folder.mkdir(exist_ok=True)
    jpeg = tiny.photo.read_bytes()
    files = {}

    def put(name, data, refuse=True):
        p = folder / name
        p.write_bytes(data)
        files[name] = (p, refuse)

    put("empty.jpg", b"")
    put("truncated.jpg", jpeg[: len(jpeg) // 3])
    put("text.jpg", b"this is not a photo\n")
    put("random.jpg", np.random.default_rng(5).integers(0, 256, 4000, dtype=np.uint8).tobytes())
    put("one.png", cv2.imencode(".png", np.zeros((1, 1), np.uint8))[1].tobytes())
    put("small.png", cv2.imencode(".png", np.full((80, 100), 128, np.uint8))[1].tobytes())
    # A PNG header claiming 30000 x 30000 px (900 MP) with almost no data: it
    # must be refused from the header, not allocated.
    ihdr = struct.pack(">IIBBBBB", 30000, 30000, 8, 0, 0, 0, 0)
    huge = (
        b"\x89PNG\r\n\x1a\n"
        + _png_chunk(b"IHDR", ihdr)
        + _png_chunk(b"IDAT", zlib.compress(b"\x00" * 64))
        + _png_chunk(b"IEND", b"")
    )
    put("huge.png", huge)
    # Damaged pixels, markers intact: decodes to something; no claim on the status.
    damaged = bytearray(jpeg)
    rng = np.random.default_rng(6)
    for i in rng.integers(len(jpeg) // 2, len(jpeg) - 10, 40):
        damaged[i] = int(rng.integers(0, 256))
    put("damaged.jpg", bytes(damaged), refuse=None)
    (folder / "folder.jpg").mkdir(exist_ok=True)
    files["folder.jpg"] = (folder / "folder.jpg", True)
    files["missing.jpg"] = (folder / "missing.jpg", True)
    return files


def _odd_cameras(folder: Path, tiny: Base) -> dict[str, tuple[Path, bool]]:
    """name -> (path, must be refused); all for the tiny base's photo."""
    cam = tiny.record["camera"]
    files = {}

    def put(name, text, refuse=True):
        p = folder / name
        p.write_bytes(text if isinstance(text, bytes) else text.encode())
        files[name] = (p, refuse)

    put("cam_good.json", json.dumps(cam), refuse=False)
    put("cam_no_fx.json", json.dumps({k: v for k, v in cam.items() if k != "fx"}))
    put("cam_no_size.json", json.dumps({k: v for k, v in cam.items() if k != "height"}))
    put("cam_wrong_size.json", json.dumps(dict(cam, width=2 * cam["width"])))
    put("cam_zero_f.json", json.dumps(dict(cam, fx=0.0)))
    put("cam_nan.json", json.dumps(dict(cam, fy=float("nan"))))
    put("cam_dist6.json", json.dumps(dict(cam, dist=[0.1] * 6)))
    put("cam_dist_text.json", json.dumps(dict(cam, dist="none")))
    put("cam_not_json.json", "{fx: 1000")
    put("cam_list.json", "[1, 2, 3]")
    put("cam_empty.json", "")
    put("cam_binary.json", b"\xff\xfe\x00\x01" * 16)
    put("cam_bad.yml", "camera_matrix: [unclosed\n  - x: {")
    put("cam_no_matrix.yml", "%YAML:1.0\n---\nimage_width: 455\n")
    files["cam_missing.json"] = (folder / "cam_missing.json", True)
    (folder / "cam_folder.json").mkdir(exist_ok=True)
    files["cam_folder.json"] = (folder / "cam_folder.json", True)
    return files


# ----------------------------------------------------------------------------
# The oracle: does a record break a hard limit? Written from the LIMITS table
# (the stated limits), independently of the validation code.


def _hard(key: str, v: float) -> bool:
    lim = LIMITS[key]
    lo, hi = lim.hard
    return (v <= lo if lim.hard_low_open else v < lo) or v > hi


def _breaks_hard_limit(rec: dict, size: tuple[int, int]) -> bool:
    W, H = size
    cam = rec["camera"]
    ranges = rec["ranges_m"]
    if any(_hard("ranges_m", r) for r in ranges):
        return True
    if (cam["width"], cam["height"]) != (W, H) or cam["fx"] <= 0 or cam["fy"] <= 0:
        return True
    for f, side in ((cam["fx"], W), (cam["fy"], H)):
        if _hard("field_of_view_deg", math.degrees(2 * math.atan(side / 2 / f))):
            return True
    if not (-0.5 <= cam["cx"] <= W - 0.5 and -0.5 <= cam["cy"] <= H - 0.5):
        return True
    k1, k2, p1, p2, k3 = (list(cam.get("dist", [0] * 5)) + [0.0])[:5]
    if any(_hard(k, v) for k, v in (("dist_k1", k1), ("dist_k2", k2), ("dist_k3", k3))):
        return True
    if _hard("dist_p", p1) or _hard("dist_p", p2):
        return True
    ends = np.asarray(rec["ends_px"], float)
    inside = (ends >= -0.5) & (ends <= np.array([W, H]) - 0.5)
    if not inside.all() or np.linalg.norm(ends[1] - ends[0]) < 2:
        return True
    s = rec.get("click_sigma_px", 2.0)
    if _hard("click_sigma_px", s) or _hard("click_sigma_share", s / max(W, H)):
        return True
    rs = np.broadcast_to(np.asarray(rec.get("range_sigma_m", 0.05), float), (2,))
    if any(
        v < 0 or _hard("range_sigma_m", v) or _hard("range_sigma_share", v / r)
        for v, r in zip(rs, ranges, strict=True)
    ):
        return True
    ls = np.broadcast_to(np.asarray(rec.get("level_sigma_deg", 0.2), float), (2,))
    if any(_hard("level_sigma_deg", v) for v in ls):
        return True
    for key, default in (
        ("roll_deg", 0.0),
        ("pitch_deg", 0.0),
        ("range_scale_sigma", 0.0),
        ("wire_bias_px", 0.0),
    ):
        if _hard(key, rec.get(key, default)):
            return True
    return False


# ----------------------------------------------------------------------------
# Mutations.

NUMERIC = [
    ("ranges_m",),
    ("ranges_m", 0),
    ("ranges_m", 1),
    ("ends_px",),
    ("ends_px", 0, 1),
    ("ends_px", 1, 0),
    ("click_sigma_px",),
    ("range_sigma_m",),
    ("range_scale_sigma",),
    ("roll_deg",),
    ("pitch_deg",),
    ("level_sigma_deg",),
    ("wire_bias_px",),
    ("camera", "fx"),
    ("camera", "fy"),
    ("camera", "cx"),
    ("camera", "cy"),
    ("camera", "width"),
    ("camera", "height"),
    ("camera", "dist"),
    ("camera", "dist", 0),
]
# Values for optional fields a base leaves out, before scaling.
STARTS = {
    "click_sigma_px": 2.0,
    "range_sigma_m": 0.05,
    "range_scale_sigma": 0.001,
    "roll_deg": 1.5,
    "pitch_deg": 12.0,
    "level_sigma_deg": [0.2, 0.2],
    "wire_bias_px": 0.3,
}
WRONG_TYPES = ["abc", "12.5", True, None, {}, [], [1.0, 2.0, 3.0], {"value": 1.0}]
REQUIRED = ["image", "camera", "ends_px", "ranges_m"]


def _get(rec, path):
    x = rec
    for k in path:
        x = x[k]
    return x


def _set(rec, path, value):
    x = rec
    for k in path[:-1]:
        x = x[k]
    x[path[-1]] = value


def _scaled(x, f):
    if isinstance(x, list):
        return [_scaled(v, f) for v in x]
    return x * f


def _misspell(rng, name: str) -> str:
    ops = [
        lambda s: s[: len(s) - 1] if s[-1] != "_" else s[:-2],  # drop the last char
        lambda s: s.rsplit("_", 1)[0] if s.count("_") else s + "s",  # drop the unit
        lambda s: s.replace("_", "", 1) if "_" in s else s + "_",  # drop an underscore
        lambda s: s.title(),  # case
    ]
    for _ in range(8):
        cand = ops[int(rng.integers(len(ops)))](name)
        if cand not in KNOWN_FIELDS and cand != name:
            return cand
    return name + "_x"


def _mutants(bases: list[Base], work: Path) -> list[Mutant]:
    rng = np.random.default_rng(SEED)
    tiny = bases[-1]
    images = _odd_images(work / "odd", tiny)
    cameras = _odd_cameras(work / "odd", tiny)
    kinds = [
        "type",
        "nonfinite",
        "scale",
        "scale",
        "scale",
        "missing",
        "extra",
        "rename",
        "image",
        "camera_file",
        "ends",
        "toplevel",
        "valid",
    ]
    out: list[Mutant] = []
    for i in range(N_MUTANTS):
        kind = kinds[i % len(kinds)]
        base = bases[int(rng.integers(len(bases)))]
        rec = copy.deepcopy(base.record)
        m = dict(base=base, kind=kind, refuse=True)
        if kind == "type":
            path = NUMERIC[int(rng.integers(len(NUMERIC)))]
            if path[0] not in rec:
                rec[path[0]] = STARTS[path[0]]
            if rng.random() < 0.15:
                path = ("truth",)
            value = WRONG_TYPES[int(rng.integers(len(WRONG_TYPES)))]
            if path == ("truth",) and value in ({}, None):
                value = "3.2 m"
            _set(rec, path, value)
            m["what"] = f"{'.'.join(map(str, path))} = {value!r}"
        elif kind == "nonfinite":
            path = NUMERIC[int(rng.integers(len(NUMERIC)))]
            if path[0] not in rec:
                rec[path[0]] = STARTS[path[0]]
            value = [math.nan, math.inf, -math.inf][int(rng.integers(3))]
            x = _get(rec, path)
            _set(rec, path, [value] * len(x) if isinstance(x, list) else value)
            m["what"] = f"{'.'.join(map(str, path))} = {value}"
        elif kind == "scale":
            path = NUMERIC[int(rng.integers(len(NUMERIC)))]
            if path[0] not in rec:
                rec[path[0]] = copy.deepcopy(STARTS[path[0]])
            f = [1e-6, 1e3, 1e6, -1.0, 0.0, 10.0, 0.1][int(rng.integers(7))]
            x = _get(rec, path)
            new = _scaled(x, f)
            if path[-1] in ("width", "height"):
                new = int(new)
            _set(rec, path, new)
            m["what"] = f"{'.'.join(map(str, path))} x {f:g}"
            m["refuse"] = True if _breaks_hard_limit(rec, base.size) else None
        elif kind == "missing":
            if rng.random() < 0.6:
                key = REQUIRED[int(rng.integers(len(REQUIRED)))]
                del rec[key]
                m["what"] = f"no {key}"
            else:
                key = ["fx", "fy", "cx", "cy", "width", "height"][int(rng.integers(6))]
                del rec["camera"][key]
                m["what"] = f"no camera.{key}"
        elif kind == "extra":
            if rng.random() < 0.5:
                known = [k for k in STARTS if k not in rec] or list(STARTS)
                orig = known[int(rng.integers(len(known)))]
                name = _misspell(rng, orig)
                m["suggest"] = orig
            else:
                name = ["colour", "operator", "weather", "notes_xyz", "_comment"][
                    int(rng.integers(5))
                ]
            rec[name] = ["a", 1.0, None, {"k": 2}][int(rng.integers(4))]
            m.update(what=f"extra field {name!r}", refuse=False, warn_field=name)
        elif kind == "rename":
            orig = REQUIRED[int(rng.integers(len(REQUIRED)))]
            name = _misspell(rng, orig)
            rec[name] = rec.pop(orig)
            m.update(what=f"{orig} renamed {name!r}", warn_field=name, suggest=orig)
        elif kind == "image":
            names = sorted(images)
            name = names[int(rng.integers(len(names)))]
            path, refuse = images[name]
            rec["image"] = str(path)
            if name == "damaged.jpg":
                rec["camera"] = copy.deepcopy(tiny.record["camera"])
                rec["ends_px"] = copy.deepcopy(tiny.record["ends_px"])
                rec["ranges_m"] = copy.deepcopy(tiny.record["ranges_m"])
                m["base"] = tiny
            m.update(what=f"image {name}", refuse=refuse)
        elif kind == "camera_file":
            rec = copy.deepcopy(tiny.record)
            names = sorted(cameras)
            name = names[int(rng.integers(len(names)))]
            path, refuse = cameras[name]
            rec["camera"] = str(path) if rng.random() < 0.5 else os.path.relpath(path, work / "m")
            m.update(base=tiny, what=f"camera file {name}", refuse=refuse)
        elif kind == "ends":
            W, H = base.size
            e = np.asarray(rec["ends_px"], float)
            j = int(rng.integers(2))
            choice = int(rng.integers(6))
            if choice == 0:
                e[j] = [W + 10.0, e[j, 1]]
            elif choice == 1:
                e[j] = [e[j, 0], -3.0]
            elif choice == 2:
                e[j] = [1e9, 1e9]
            elif choice == 3:
                e[1] = e[0]
            elif choice == 4:
                e[1] = e[0] + 0.5
            else:  # near the border: valid, with a warning
                e[j] = [0.0, e[j, 1]]
            rec["ends_px"] = e.tolist()
            m.update(what=f"ends {e.round(1).tolist()}", refuse=choice < 5)
        elif kind == "toplevel":
            texts = [
                "[]",
                '"a string"',
                "42",
                "null",
                "{}",
                "{not json",
                "",
                '{"image": "a.jpg"',
                "[" * 100000,
                '{"ranges_m": ' + "9" * 5000 + "}",
                "\udcff",
            ]
            text = texts[int(rng.integers(len(texts)))]
            out.append(Mutant(what=f"file {text[:20]!r}", text=text, **m))
            continue
        else:  # valid: small, plausible perturbations
            e = np.asarray(rec["ends_px"], float) + rng.normal(0, 2.0, (2, 2))
            rec["ends_px"] = e.tolist()
            rec["ranges_m"] = [r * (1 + rng.normal(0, 0.01)) for r in rec["ranges_m"]]
            if rng.random() < 0.5:
                rec["click_sigma_px"] = float(rng.uniform(0.5, 5))
            if rng.random() < 0.3:  # the other order, consistently
                rec["ends_px"], rec["ranges_m"] = rec["ends_px"][::-1], rec["ranges_m"][::-1]
            m.update(what="valid perturbation", refuse=False)
        out.append(Mutant(text=json.dumps(rec), **m))
    return out


# ----------------------------------------------------------------------------
# The checks.


def _run(paths: list[Path], method: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    argv = ["measure", *map(str, paths), "--json", "--no-cache", "--uncertainty", "none"]
    if method == "paper":
        argv += ["--method", "paper"]
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = cli.main(argv)
    return code, out.getvalue(), err.getvalue()


def _check_one(mut: Mutant, path: Path, code: int, out: str, err: str) -> dict:
    where = f"{path.name} ({mut.base.name}, {mut.kind}: {mut.what})"
    assert "Traceback" not in out + err, where
    lines = out.splitlines()
    assert len(lines) == 1, (where, out)
    d = json.loads(lines[0])
    assert isinstance(d, dict) and d["record"] == str(path), where
    assert "internal error" not in d["message"], (where, d["message"])
    assert code == (0 if d["status"] == "ok" else 1), (where, code, d["status"])
    assert d["status"] in STATUSES | {"error"}, where
    assert d["model"] in ("catenary", "parabola"), (where, d["model"])
    if mut.refuse:
        assert d["status"] == "error", (where, d["status"], d["message"])
    if mut.refuse is False:
        assert d["status"] != "error", (where, d["message"])
    if d["status"] == "error":
        assert d["sag_m"] is None and str(path) not in d["message"], (where, d["message"])
    if mut.warn_field:
        mine = [w for w in d["warnings"] if w.startswith(f"'{mut.warn_field}': unknown field")]
        assert mine, (where, d["warnings"])
        if mut.suggest:
            assert mine[0].endswith(f"did you mean '{mut.suggest}'?"), (where, mine)
        assert f"{path}: warning: {mine[0]}" in err.splitlines(), (where, err)
    assert len(err.splitlines()) == len(d["warnings"]), (where, err)
    return d


@pytest.fixture(scope="module")
def mutants(bases, work) -> list[tuple[Mutant, Path]]:
    folder = work / "m"
    folder.mkdir()
    out = []
    for i, mut in enumerate(_mutants(bases, work)):
        p = folder / f"m{i:03d}.json"
        p.write_text(mut.text, encoding="utf-8", errors="surrogateescape")
        out.append((mut, p))
    return out


def test_mutant_mix(mutants):
    """The set is what the docstring says: >= 300, mostly refused, some measured."""
    assert len(mutants) >= 300
    kinds = {m.kind for m, _ in mutants}
    assert len(kinds) == 11
    n_refuse = sum(bool(m.refuse) for m, _ in mutants)
    n_valid = sum(m.refuse is False for m, _ in mutants)
    assert n_refuse > 0.6 * len(mutants) and n_valid >= 40, (n_refuse, n_valid)


def test_fuzzed_records_through_the_cli(mutants):
    rng = np.random.default_rng(SEED + 1)
    validated_only = 0
    statuses: dict[str, int] = {}
    sample_budget = MAX_MEASURED_SAMPLE_MUTANTS
    for mut, path in mutants:
        if mut.base.method == "paper" and mut.refuse is not True:
            # A record that passes validation would be measured at full size:
            # measure a seeded sample, validate the rest.
            try:
                rec = load_record(path)
            except ValueError:
                rec = None
            if rec is not None and (sample_budget <= 0 or rng.random() > 0.3):
                try:
                    check_geometry(rec, rec.camera)
                except ValueError:
                    pass
                else:
                    if mut.warn_field:
                        assert any(w.startswith(f"'{mut.warn_field}'") for w in rec.warnings)
                    validated_only += 1
                    continue
            if rec is not None:
                sample_budget -= 1
        code, out, err = _run([path], mut.base.method)
        d = _check_one(mut, path, code, out, err)
        statuses[d["status"]] = statuses.get(d["status"], 0) + 1
    measured = sum(v for k, v in statuses.items() if k != "error")
    assert measured >= 25, statuses
    assert statuses.get("ok", 0) >= 10, statuses
    assert statuses.get("error", 0) + measured + validated_only == len(mutants)


def test_a_handful_in_a_subprocess(mutants, work):
    """The installed entry point, as a user runs it: one line per record, in
    order, exit code 1, no traceback (refused mutants only, so no compilation)."""
    picked = [(m, p) for m, p in mutants if m.refuse][:12]
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    proc = subprocess.run(
        [sys.executable, "-m", "sagjax.cli", "measure", *(str(p) for _, p in picked), "--no-cache"],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    assert proc.returncode == 1, proc.stderr[-2000:]
    assert "Traceback" not in proc.stdout + proc.stderr
    lines = proc.stdout.splitlines()
    assert len(lines) == len(picked), proc.stdout
    for line, (_, p) in zip(lines, picked, strict=True):
        assert re.match(rf"^{re.escape(str(p))}: ERROR: ", line), line
        assert line.count(str(p)) == 1, line
