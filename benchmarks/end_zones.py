"""End zones: does a conductor that leaves the catenary near its support drag
the curve or the sag?

Near a support a real conductor may run over a pin insulator, a clamp or a
jumper rather than follow the catenary through the attachment point (the
real photo in `../shared/examples` shows it). `synth.SceneSpec.end_zone_m`
and `end_zone_rise_m` paint such a wire: above the catenary by
rise x sin(pi s / length) over `length` metres from the attachment, 0 at
both ends of the zone. The truth (sag, centreline) stays the catenary's, and
the clicks stay on the attachment points.

For each view (pole-to-pole field span, 40 m, seen from two distances),
each render seed, and each zone (length at end 1 only or at both ends,
rise), the scene is measured at the defaults with the linear budget, and
compared with the same seed without a zone. Reported per zone:

- statuses;
- curve RMS to the catenary over the middle 90 % of the span (px), the
  drag on the curve itself, and over the zone (px);
- sag error (%), its change from the same seed without a zone, and z =
  error / the budget's std; how many truths the 95 % interval holds.

Run: `python benchmarks/end_zones.py [--seeds 4] [--name end_zones]`
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from _common import write_results
from broad_set import polyline_distance_px

import sagjax
from sagjax import synth

# Two views of one 40 m span between poles (insulators drawn): the default
# pose, 40 m off the line, and a farther one; no other conductors, so what
# moves is the end zone's doing.
VIEWS = {
    "40 m off the line": dict(position_m=(20.0, -40.0, 1.5)),
    "70 m off the line": dict(position_m=(20.0, -70.0, 1.5), pitch_deg=5.0),
}
BASE = dict(n_neighbour_phases=0, n_crossing_lines=0, n_buildings=1, n_trees=2)
ZONES_M = (1.0, 2.0, 4.0)  # 2.5-10 % of the span
RISES_M = (0.1, 0.25, 0.5)
WHERE = ("end 1", "both ends")


def measure(spec: synth.SceneSpec, seed: int) -> dict:
    scene = synth.render(spec, seed=seed)
    gray = scene.gray()
    m = sagjax.measure(dict(scene.record, image="scene.jpg"), image=gray, uncertainty="linear")
    t = scene.truth
    true_sag = float(t["sag_m"])
    truth = np.asarray(t["centreline_px"], float)
    painted = np.asarray(t.get("wire_centreline_px", truth), float)
    row = {
        "status": m.status,
        "reason": m.diagnostics.get("choice_reason") or "",
        "max_lift_px": float(np.max(polyline_distance_px(painted, truth))),
    }
    if m.curve_px is None or m.sag_m is None:
        return row
    s_frac = np.asarray(t["centreline_s_m"], float) / float(t["span_m"])
    # Distance of the truth's samples to the fitted curve, split by where on
    # the span they lie.
    d = polyline_distance_px(truth, np.asarray(m.curve_px, float))
    zone_1, zone_2 = (z / float(t["span_m"]) for z in spec.end_zone_m)
    middle = (s_frac >= 0.05) & (s_frac <= 0.95)
    in_zone = (s_frac < zone_1) | (s_frac > 1.0 - zone_2)
    lin = (m.uncertainty or {}).get("linear") or {}
    std = float(lin.get("std_m", float("nan")))
    lo, hi = lin.get("interval_95_m", (float("nan"), float("nan")))
    err = float(m.sag_m) - true_sag
    row |= {
        "sag_error_pct": 100.0 * err / true_sag,
        "z": err / std if std > 0 else float("nan"),
        "covered": bool(lo <= true_sag <= hi),
        "std_pct": 100.0 * std / true_sag,
        "rms_middle_px": float(np.sqrt(np.mean(d[middle] ** 2))),
        "rms_zone_px": float(np.sqrt(np.mean(d[in_zone] ** 2))) if in_zone.any() else None,
    }
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--name", default="end_zones")
    args = ap.parse_args()
    t0 = time.time()
    rows = []
    for view, pose in VIEWS.items():
        for seed in range(args.seeds):
            base = synth.SceneSpec(**BASE, **pose)
            ref = measure(base, seed)
            rows.append(
                {"view": view, "seed": seed, "zone_m": 0.0, "rise_m": 0.0, "where": "-"} | ref
            )
            print(view, seed, "no zone", ref, flush=True)
            for where in WHERE:
                for zone in ZONES_M:
                    for rise in RISES_M:
                        zones = (zone, 0.0) if where == "end 1" else (zone, zone)
                        spec = synth.SceneSpec(
                            **BASE, **pose, end_zone_m=zones, end_zone_rise_m=rise
                        )
                        r = measure(spec, seed)
                        if "sag_error_pct" in r and "sag_error_pct" in ref:
                            r["change_pct"] = r["sag_error_pct"] - ref["sag_error_pct"]
                        rows.append(
                            {
                                "view": view,
                                "seed": seed,
                                "zone_m": zone,
                                "rise_m": rise,
                                "where": where,
                            }
                            | r
                        )
                        print(view, seed, where, zone, rise, r, flush=True)

    def agg(sel):
        ok = [r for r in sel if "sag_error_pct" in r]
        lifts = [r["max_lift_px"] for r in sel]
        statuses = {}
        for r in sel:
            k = r["status"] + (f"/{r['reason']}" if r["reason"] else "")
            statuses[k] = statuses.get(k, 0) + 1

        def values(key):
            return [r[key] for r in ok if r.get(key) is not None]

        def med(key):
            return float(np.median(values(key))) if values(key) else float("nan")

        def mx(key):
            return float(np.max(np.abs(values(key)))) if values(key) else float("nan")

        return {
            "n": len(sel),
            "statuses": statuses,
            "lift_px": float(np.median(lifts)) if lifts else float("nan"),
            "rms_middle_px": med("rms_middle_px"),
            "rms_zone_px": med("rms_zone_px") if any(r.get("rms_zone_px") for r in ok) else None,
            "abs_change_pct_max": mx("change_pct") if any("change_pct" in r for r in ok) else None,
            "abs_err_pct_max": mx("sag_error_pct"),
            "abs_z_max": mx("z"),
            "covered": sum(r["covered"] for r in ok),
            "with_interval": len(ok),
        }

    table = []
    for view in VIEWS:
        keys = [(0.0, 0.0, "-")] + [(z, h, w) for w in WHERE for z in ZONES_M for h in RISES_M]
        for zone, rise, where in keys:
            sel = [
                r
                for r in rows
                if r["view"] == view
                and r["zone_m"] == zone
                and r["rise_m"] == rise
                and r["where"] == where
            ]
            table.append({"view": view, "zone_m": zone, "rise_m": rise, "where": where} | agg(sel))
    all_zone = [r for r in rows if r["zone_m"] > 0 and "sag_error_pct" in r]
    summary = {
        "zone_scenes": sum(r["zone_m"] > 0 for r in rows),
        "ok": sum(r["status"] == "ok" for r in rows if r["zone_m"] > 0),
        "covered": sum(r["covered"] for r in all_zone),
        "with_interval": len(all_zone),
        "rms_middle_px_max": float(np.max([r["rms_middle_px"] for r in all_zone]))
        if all_zone
        else None,
        "abs_change_pct_max": float(
            np.max([abs(r["change_pct"]) for r in all_zone if "change_pct" in r])
        )
        if all_zone
        else None,
        "abs_z_max": float(np.max([abs(r["z"]) for r in all_zone])) if all_zone else None,
    }
    f = lambda v, p=2: "-" if v is None else f"{v:.{p}f}"  # noqa: E731
    lines = [
        f"End zones on a 40 m pole-to-pole span (insulators drawn, no other conductors), "
        f"{args.seeds} render seeds per row, exact inputs, `measure(..., uncertainty='linear')`. "
        f"Wall time {(time.time() - t0) / 60:.1f} min.",
        "",
        f"Over all {summary['zone_scenes']} scenes with a zone: {summary['ok']} ok; the linear 95 % "
        f"interval holds the truth in {summary['covered']}/{summary['with_interval']}; the curve "
        f"stays within {f(summary['rms_middle_px_max'])} px RMS of the catenary over the middle 90 % "
        f"of the span; the sag moves by at most {f(summary['abs_change_pct_max'])} % from the same "
        f"seed without a zone; |z| <= {f(summary['abs_z_max'])}.",
        "",
        "| view | zone (m) | where | rise (m) | lift (px) | statuses | curve RMS, middle 90 % (px) "
        "| curve RMS, zone (px) | max abs sag change vs no zone (%) | max abs sag error (%) "
        "| max abs z | interval holds truth |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for t in table:
        lines.append(
            f"| {t['view']} | {t['zone_m']:g} | {t['where']} | {t['rise_m']:g} | {f(t['lift_px'], 1)} "
            f"| {t['statuses']} | {f(t['rms_middle_px'])} | {f(t['rms_zone_px'])} "
            f"| {f(t['abs_change_pct_max'])} | {f(t['abs_err_pct_max'])} | {f(t['abs_z_max'])} "
            f"| {t['covered']}/{t['with_interval']} |"
        )
    rerun = "python benchmarks/end_zones.py" + (f" --seeds {args.seeds}" if args.seeds != 4 else "")
    if args.name != "end_zones":
        rerun += f" --name {args.name}"
    write_results(
        args.name,
        {"args": vars(args), "summary": summary, "table": table, "rows": rows},
        "\n".join(lines) + "\n",
        rerun=rerun,
    )
    print(lines[2])


if __name__ == "__main__":
    main()
