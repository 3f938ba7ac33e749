"""Probe: the segment statistic on the clipped, edge-penalised ridge map
(now) against a linear one (oriented second derivative across the curve,
averaged over the segment, edge penalty applied AFTER the average), along
the TRUE centreline and along parallel curves far from it (the null).

Run: python benchmarks/linear_probe.py 2:44:28 ...
"""

from __future__ import annotations

import sys

import cv2
import families as F
import numpy as np

import sagjax._evidence as ev
import sagjax._refine as RF
from sagjax.synth.support import supportability

S = RF.STATION_SIGMA_PX
W_EDGE = 2.0


def bilinear(img, x, y):
    return cv2.remap(
        img,
        x.astype(np.float32),
        y.astype(np.float32),
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_REFLECT,
    )


def linear_profiles(der, pts, nrm, offs):
    Ixx, Iyy, Ixy, Ix, Iy = der
    q = pts[:, None, :] + offs[None, :, None] * nrm[:, None, :]
    x, y = q[..., 0], q[..., 1]
    nx, ny = nrm[:, None, 0], nrm[:, None, 1]
    L = (
        S
        * S
        * (
            nx * nx * bilinear(Ixx, x, y)
            + 2 * nx * ny * bilinear(Ixy, x, y)
            + ny * ny * bilinear(Iyy, x, y)
        )
    )
    E = S * (nx * bilinear(Ix, x, y) + ny * bilinear(Iy, x, y))
    return L, E


def seg_stat_linear(der, curve, reach):
    pts, nrm, tf = RF.segment_stations(curve, der[0].shape)
    offs = np.linspace(-RF.PROFILE_HALF_PX, RF.PROFILE_HALF_PX, RF.N_PROFILE_OFFSETS)
    L, E = linear_profiles(der, pts, nrm, offs)
    mL, mE = RF._segment_means(L, tf), RF._segment_means(E, tf)
    stat = np.abs(mL) - W_EDGE * np.abs(mE)
    bg, scale = RF._segment_null(offs, stat)
    near = stat[:, np.abs(offs) <= reach]
    return (near.max(axis=1) - bg) / scale


def main(argv):
    for s in argv:
        fam, seed, i = (int(x) for x in s.split(":"))
        spec = F.specs_of(fam, i + 1, seed)[i]
        scene = F.render_of(fam, spec, F.RENDER_SEED_STRIDE * seed + i)
        gray = scene.gray().astype(np.float32)
        sup = supportability(scene, gray)
        truth = np.asarray(scene.truth["centreline_px"], float)
        lsf = sup["blur_fwhm_px"] / 2.355
        der = ev._gauss_derivatives(gray, S)
        maps = RF.dense_maps(ev.ridge_response(gray, S), 1.0)
        reach = RF.ON_TOL_WIDTHS * lsf
        a = RF.segment_snr(maps, truth, reach, gray.shape)
        b = seg_stat_linear(der, truth, reach)
        nulls_a, nulls_b = [], []
        for d in (-60, -45, -30, 30, 45, 60):
            c = RF.offset_curve(truth, d)
            nulls_a.append(RF.segment_snr(maps, c, reach, gray.shape))
            nulls_b.append(seg_stat_linear(der, c, reach))
        na, nb = np.concatenate(nulls_a), np.concatenate(nulls_b)
        print(
            f"f{fam} s{seed} #{i} {gray.shape[1]}x{gray.shape[0]} supp {sup['supportable']} "
            f"median MF SNR {sup['median_segment_snr']:.1f}"
        )
        print("  MF   :", " ".join(f"{v:5.1f}" for v in sup["segment_snr"]))
        print(
            "  now  :",
            " ".join(f"{v:5.1f}" for v in a),
            f" share>=3.5 {np.nanmean(a >= 3.5):.2f}  null>=3.5 {np.nanmean(na >= 3.5):.2f}",
        )
        print(
            "  lin  :",
            " ".join(f"{v:5.1f}" for v in b),
            f" share>=3.5 {np.nanmean(b >= 3.5):.2f}  null>=3.5 {np.nanmean(nb >= 3.5):.2f}",
        )
        sys.stdout.flush()


if __name__ == "__main__":
    main(sys.argv[1:])
