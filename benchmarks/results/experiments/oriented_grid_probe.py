"""Would a curve-oriented coarse fitness put the grid's best on the wire?

Run from the repository root:
    python benchmarks/results/experiments/oriented_grid_probe.py FAMILY SEED INDEX ...
"""

import sys

sys.path.insert(0, "benchmarks")  # run from the repository root:
# python benchmarks/results/experiments/oriented_grid_probe.py FAMILY SEED INDEX ...
import broad_set as bs
import cv2
import families as fam
import numpy as np

from sagjax import _evidence as ev
from sagjax import _refine as RF

got = {}
_o = RF._coarse_seed


def spy(p, grid_ratio):
    s = _o(p, grid_ratio)
    got["p"] = p
    got["seed"] = s
    return s


RF._coarse_seed = spy


def oriented_J(p, ratios, edge_w=2.0, mode="oriented"):
    small, f = RF._reduce(p.gray)
    (g, g1, g2), _ = ev._gauss_kernels(RF.COARSE_SIGMA_PX)
    b = cv2.BORDER_REFLECT
    Ixx = cv2.sepFilter2D(small, cv2.CV_32F, g2, g, borderType=b)
    Iyy = cv2.sepFilter2D(small, cv2.CV_32F, g, g2, borderType=b)
    Ixy = cv2.sepFilter2D(small, cv2.CV_32F, g1, g1, borderType=b)
    Ix = cv2.sepFilter2D(small, cv2.CV_32F, g1, g, borderType=b)
    Iy = cv2.sepFilter2D(small, cv2.CV_32F, g, g1, borderType=b)
    grad = np.hypot(Ix, Iy)
    iso = ev.ridge_response(small, RF.COARSE_SIGMA_PX)
    sat = RF._saturation(iso)
    s = RF.COARSE_SIGMA_PX
    H, W = p.gray.shape
    n = RF.n_samples_for(int(W / f), int(H / f), RF.COARSE_SPACING_PX)
    ks = RF.k_from_sag_ratio(p.model, ratios, p.q)
    clicked = np.asarray(p.span.ends_px)
    out = []

    def samp(img, x, y):
        return cv2.remap(
            img,
            x.astype(np.float32),
            y.astype(np.float32),
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=0,
        )[:, 0]

    for k in ks:
        c = p.curve(float(k), clicked, n)
        pts = (c + 0.5) / f - 0.5
        x, y = pts[:, :1], pts[:, 1:]
        t = np.gradient(pts, axis=0)
        t /= np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-9)
        nx, ny = -t[:, 1], t[:, 0]
        if mode == "oriented":
            d = nx**2 * samp(Ixx, x, y) + 2 * nx * ny * samp(Ixy, x, y) + ny**2 * samp(Iyy, x, y)
            r = np.maximum(s * s * np.abs(d) - edge_w * s * samp(grad, x, y), 0.0)
        else:
            r = samp(iso, x, y)
        v = sat * np.tanh(r / sat)
        inside = (
            (x[:, 0] > 0)
            & (x[:, 0] < small.shape[1] - 1)
            & (y[:, 0] > 0)
            & (y[:, 0] < small.shape[0] - 1)
        )
        v = np.where(inside, v, 0.0)
        seg = np.linalg.norm(np.diff(c, axis=0), axis=1)
        w = np.concatenate([seg[:1], seg[1:] + seg[:-1], seg[-1:]]) * 0.5
        out.append(float(np.sum(v * w) / max(np.sum(w), 1e-9)))
    return np.array(out)


family, seed = int(sys.argv[1]), int(sys.argv[2])
idx = [int(a) for a in sys.argv[3:]]
specs = fam.specs_of(family, max(idx) + 1, seed)
for i in idx:
    scene = fam.render_of(family, specs[i], fam.RENDER_SEED_STRIDE * seed + i)
    gray = scene.gray()
    truth = scene.truth
    record = dict(scene.record, image=f"f{family}_{i:03d}.jpg")
    m, row = bs.run_method(record, gray, truth, np.asarray(truth["centreline_px"], float), "refine")
    p, sd = got["p"], got["seed"]
    r = np.asarray(sd.grid_ratio)
    Jo = oriented_J(p, r)
    Ji = oriented_J(p, r, mode="iso")
    tr = truth["sag_ratio"]

    def desc(J, r=r, tr=tr):
        b = int(np.argmax(J))
        return f"best {r[b]:.3f} J(true)/best {np.interp(tr, r, J) / J[b]:.2f}"

    print(
        i,
        row["status"],
        f"rms {row['curve_rms_px']:.1f} true {tr:.3f}",
        "| stored:",
        desc(np.asarray(sd.grid_fitness)),
        "| iso:",
        desc(Ji),
        "| oriented:",
        desc(Jo),
        flush=True,
    )
