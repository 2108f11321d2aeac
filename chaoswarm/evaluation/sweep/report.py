"""report.md of a sweep: where adaptation pays, in words, and the per-point table."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from chaoswarm.evaluation.stats import holm
from chaoswarm.evaluation.sweep.spec import Axis, SweepPoint, SweepSpec, _fmt, _unit
from chaoswarm.evaluation.sweep.table import ALPHA, Comparison, _both, _Table


def _pp(x: float | None, sign: str = "+") -> str:
    """A coverage fraction difference in percentage points; 2 decimals below 1 pp."""
    if x is None:
        return "–"
    return f"{100 * x:{sign}.{1 if abs(x) >= 0.01 else 2}f} pp"


def _p(p: float | None) -> str:
    return "–" if p is None else (f"{p:.2g}" if p >= 0.001 else "< 0.001")


def _order(axis: Axis) -> list[int]:
    """Value indices in ascending order for numeric axes, file order otherwise."""
    idx = list(range(len(axis.values)))
    return sorted(idx, key=lambda i: axis.values[i]) if axis.numeric else idx


def _points_with(points: Sequence[SweepPoint], path: str, value: Any) -> list[int]:
    return [p.index for p in points if p.value(path) == value]


def _range_text(axis: Axis, group: list[int], order: list[int]) -> str:
    """Words for a run of consecutive axis values: "≤ 0.1 s", "≥ 3 m", "0.3–1 s", "= 5 m/s"."""
    name = axis.path
    u = _unit(axis.path)
    vals = [_fmt(axis.values[i]) for i in group]
    if not axis.numeric:
        return f"{name} = {', '.join(vals)}"
    first, last = order.index(group[0]), order.index(group[-1])
    if len(group) == len(order):
        return f"every {name} tested ({vals[0]}–{vals[-1]}{u})"
    if len(group) == 1:
        return f"{name} = {vals[0]}{u}"
    if first == 0:
        return f"{name} ≤ {vals[-1]}{u}"
    if last == len(order) - 1:
        return f"{name} ≥ {vals[0]}{u}"
    return f"{name} {vals[0]}–{vals[-1]}{u}"


def _p_bound(ps: list[float]) -> str:
    """ "p = 0.003" for one p, "p ≤ 0.02" for the largest of several, "p < 0.001" below that."""
    top = max(ps)
    if top < 0.001:
        return "p < 0.001"
    return f"p {'=' if len(ps) == 1 else '≤'} {_p(top)}"


def _group_text(verdict: str, axis: Axis, group: list[int], cmps: dict[int, Comparison]) -> str:
    """The claim about a run of consecutive axis values that share a verdict."""
    cs = [cmps[i] for i in group]
    ds = [c.delta.mean for c in cs if c.delta.mean is not None]
    ps = [c.p for c in cs if c.p is not None]
    u = _unit(axis.path)
    if verdict in ("pays", "hurts"):
        sign = 1.0 if verdict == "pays" else -1.0
        mags = sorted(sign * d for d in ds)
        lo, hi = _pp(mags[0], ""), _pp(mags[-1], "")
        span = lo if lo == hi else f"{lo[:-3]}–{hi}"
        who = "adaptive beats fixed" if verdict == "pays" else "fixed beats adaptive"
        return f"{who} by {span} ({_p_bound(ps)})"

    def one(i: int) -> str:
        label = f"{_fmt(axis.values[i])}{u}: " if len(group) > 1 else ""
        return f"{label}Δ = {_pp(cmps[i].delta.mean)}, p = {_p(cmps[i].p)}"

    parts = "; ".join(one(i) for i in group)
    if not ps:
        return f"there are too few paired runs to test ({parts})"
    return f"the difference is not significant ({parts})"


def _axis_sentence(axis: Axis, tab: _Table, points: Sequence[SweepPoint]) -> str:
    order = _order(axis)
    cmps = {i: tab.compare(_points_with(points, axis.path, axis.values[i])) for i in order}
    groups: list[tuple[str, list[int]]] = []
    for i in order:
        c = cmps[i]
        v = "none" if c is None else c.verdict
        if groups and groups[-1][0] == v:
            groups[-1][1].append(i)
        else:
            groups.append((v, [i]))
    clauses = []
    for v, g in groups:
        where = _range_text(axis, g, order)
        if v == "none":
            clauses.append(f"at {where} no trial finished in both modes")
            continue
        clauses.append(f"at {where} {_group_text(v, axis, g, cmps)}")
    text = "; ".join(clauses)
    pooled = " (pooled over the other axes)" if len(points[0].values) > 1 else ""
    return f"- **{axis.path}**{pooled}: {text[0].upper() + text[1:]}."


def _min_p(n: int) -> float | None:
    """Smallest two-sided Mann–Whitney p possible with n vs n (complete separation)."""
    from chaoswarm.evaluation.stats import mann_whitney

    if n < 2:
        return None
    return mann_whitney(np.arange(n, 2 * n, dtype=float), np.arange(n, dtype=float)).p


def _point_by_point(points: Sequence[SweepPoint], per: dict[int, Comparison | None]) -> list[str]:
    """How many points gain or lose significantly (raw and Holm), and the extremes."""
    out: list[str] = []
    tested = [i for i, c in per.items() if c is not None and c.p is not None]
    if len(points) > 1 and tested:
        adj = dict(zip(tested, holm([per[i].p for i in tested]), strict=True))
        pays = [i for i in tested if per[i].verdict == "pays"]
        hurts = [i for i in tested if per[i].verdict == "hurts"]
        holm_pays = [i for i in pays if adj[i] < ALPHA]
        holm_hurts = [i for i in hurts if adj[i] < ALPHA]
        out.append(
            f"Point by point, adaptation pays significantly (p < {ALPHA:g}, uncorrected) at "
            f"{len(pays)} of {len(tested)} tested points and hurts at {len(hurts)}; after Holm "
            f"correction over the points, {len(holm_pays)} gain(s) and {len(holm_hurts)} loss(es) "
            f"remain. With {len(tested)} tests, about {ALPHA * len(tested):.1f} would reach "
            "p < 0.05 by chance alone."
        )
        with_d = [i for i in tested if per[i].delta.mean is not None]
        best = max(with_d, key=lambda i: per[i].delta.mean)
        worst = min(with_d, key=lambda i: per[i].delta.mean)
        out.append(
            f"Largest gain: point {best} ({points[best].label()}), {_pp(per[best].delta.mean)} "
            f"(p = {_p(per[best].p)}). Largest loss or smallest gain: point {worst} "
            f"({points[worst].label()}), {_pp(per[worst].delta.mean)} (p = {_p(per[worst].p)})."
        )
        out.append("")
    return out


def _sample_note(per: dict[int, Comparison | None]) -> list[str]:
    """What the number of paired trials per point allows a per-point test to show."""
    out: list[str] = []
    ns = sorted({c.n for c in per.values() if c is not None})
    if ns:
        n = ns[0]
        floor = _min_p(n)
        note = f"Each point has {'–'.join(map(str, (ns[0], ns[-1]))) if len(ns) > 1 else n} paired trial(s)."
        if floor is None:
            note += " That is too few for any per-point test."
        elif floor >= ALPHA:
            note += (
                f" With n = {n} per mode no per-point difference can reach p < {ALPHA:g} "
                f"(the smallest possible Mann–Whitney p is {floor:.3f}), so read the per-point "
                "differences as descriptive and rely on the pooled per-axis statements."
            )
        elif n < 10:
            note += (
                f" That is a small sample: a per-point test only detects large effects "
                f"(the smallest possible p is {floor:.2g}); per-point non-significance is "
                "weak evidence of no effect."
            )
        out.append(note)
        out.append("")
    return out


#: The figures of "How the swarm degrades": (metric, words, scale, unit, decimals).
DEGRADATION = (
    ("true_coverage", "true coverage", 100.0, "%", 1),
    ("false_claimed", "falsely claimed share of the claimed cells", 100.0, "%", 1),
    ("crashes", "crashes per run", 1.0, "", 2),
    ("min_separation_m", "closest approach of two drones", 1.0, " m", 1),
    ("track_error_deg", "steady track error", 1.0, "°", 2),
    ("energy_wh", "energy", 1.0, " Wh", 1),
)


def _trend(lo: float, hi: float, decimals: int) -> str:
    if round(lo, decimals) == round(hi, decimals):
        return "stays at"
    return "rises" if hi > lo else "falls"


def render_degradation(spec: SweepSpec, points: Sequence[SweepPoint], tab: _Table) -> list[str]:
    """The "How the swarm degrades" section (physics sweeps): per axis and mode, each
    figure of :data:`DEGRADATION` at the first and the last value of the axis (means over
    the finished runs there, pooled over the other axes), in words. Empty on the grid."""
    if tab.primary != "true_coverage":
        return []
    modes = [m.value for m in spec.modes]
    out = ["## How the swarm degrades", ""]
    out.append(
        "Means over the finished runs at the first and last value of each axis (pooled over "
        "the other axes). True coverage is measured from the true positions; the falsely "
        "claimed share is what the swarm claims but never truly scanned."
    )
    out.append("")
    for axis in spec.axes:
        order = _order(axis)
        if len(order) < 2 or not axis.numeric:
            continue
        first, last = axis.values[order[0]], axis.values[order[-1]]
        p0 = _points_with(points, axis.path, first)
        p1 = _points_with(points, axis.path, last)
        u = _unit(axis.path)
        for m in modes:
            parts = []
            for key, words, scale, unit, dec in DEGRADATION:
                v0, v1 = tab.values(p0, m, key), tab.values(p1, m, key)
                if not (np.isfinite(v0).any() and np.isfinite(v1).any()):
                    continue
                a, b = scale * float(np.nanmean(v0)), scale * float(np.nanmean(v1))
                trend = _trend(a, b, dec)
                if trend == "stays at":
                    parts.append(f"{words} stays at {a:.{dec}f}{unit}")
                else:
                    parts.append(f"{words} {trend} from {a:.{dec}f} to {b:.{dec}f}{unit}")
            if parts:
                text = "; ".join(parts)
                out.append(
                    f"- **{axis.path}** {_fmt(first)} → {_fmt(last)}{u}, `{m}`: "
                    f"{text[0].upper() + text[1:]}."
                )
    out.append("")
    return out


def render_findings(
    spec: SweepSpec, points: Sequence[SweepPoint], rows: list[dict[str, Any]]
) -> str:
    """The "Where adaptation pays" section of report.md, in words, from the numbers."""

    modes = [m.value for m in spec.modes]
    tab = _Table(rows, points)
    out = ["## Where adaptation pays", ""]
    if not _both(modes):
        out.append(
            "This sweep does not fly both `adaptive` and `fixed`, so there is no comparison; "
            "see the per-point means below."
        )
        return "\n".join(out) + "\n"
    allp = [p.index for p in points]
    overall = tab.compare(allp)
    if overall is None:
        out.append("No trial finished in both modes at any point: nothing to compare.")
        return "\n".join(out) + "\n"
    sig = "significant" if overall.verdict != "ns" else "not significant"
    if tab.primary == "true_coverage":
        ca, cf = tab.paired(allp, "coverage")
        fa, ff = tab.paired(allp, "false_claimed")
        out.append(
            "Physics plant: every comparison here is on the **true coverage** (cells a drone "
            "really scanned, from the true positions). Beside it, the swarm's *claimed* "
            f"coverage (what it believes from its reports): adaptive {100 * np.nanmean(ca):.1f}%, "
            f"fixed {100 * np.nanmean(cf):.1f}%; of the claimed cells, falsely claimed "
            f"(never truly scanned): adaptive {100 * np.nanmean(fa):.1f}%, fixed "
            f"{100 * np.nanmean(ff):.1f}%."
        )
        out.append("")
    what = "truly covers" if tab.primary == "true_coverage" else "covers"
    out.append(
        f"Over all {len(points)} points ({overall.n} paired runs), adaptive {what} "
        f"{100 * overall.adaptive:.1f}% and fixed {100 * overall.fixed:.1f}% on average: "
        f"Δ = {_pp(overall.delta.mean)} (95% CI {_pp(overall.delta.lo)} to {_pp(overall.delta.hi)}), "
        f"Mann–Whitney p = {_p(overall.p)} ({sig} at α = {ALPHA:g}), A12 = "
        f"{'–' if overall.a12 is None else f'{overall.a12:.2f}'}; adaptive wins {overall.wins}, "
        f"loses {overall.losses} and ties {overall.ties} of the paired runs."
    )
    out.append("")
    if len(points) > 1:
        for axis in spec.axes:
            if len(axis.values) > 1:
                out.append(_axis_sentence(axis, tab, points))
        out.append("")
    per = {p.index: tab.compare([p.index]) for p in points}
    out += _point_by_point(points, per)
    out += _sample_note(per)
    out += render_degradation(spec, points, tab)
    failed = sum(r.get("status") != "ok" for r in rows)
    if failed:
        out.append(
            f"{failed} run(s) failed and are left out; each comparison uses only the trials "
            "that finished in both modes (see runs.csv, column error)."
        )
        out.append("")
    return "\n".join(out) + "\n"


def _comparison_cells(r: dict[str, Any]) -> list[str]:
    """Δ, p, Holm p, A12, W/L/T and the verdict of one point's adaptive-vs-fixed summary."""
    d = r.get("delta_coverage")
    a12 = r.get("a12")
    pv = r.get("mwu_p")
    verdict = (
        "–" if pv is None else ("ns" if pv >= ALPHA else ("pays" if (d or 0) > 0 else "hurts"))
    )
    return [
        "–" if d is None else f"{100 * d:+.1f}",
        _p(pv),
        _p(r.get("mwu_p_holm")),
        "–" if a12 is None else f"{a12:.2f}",
        "–" if r.get("wins") is None else f"{r['wins']}/{r['losses']}/{r['ties']}",
        verdict,
    ]


def render_report(
    spec: SweepSpec,
    points: Sequence[SweepPoint],
    rows: list[dict[str, Any]],
    summary: list[dict[str, Any]],
    findings: str,
    pngs: Sequence[str] = (),
) -> str:
    """report.md: what was swept, the findings in words, the per-point table and the figures."""
    modes = [m.value for m in spec.modes]
    out = [f"# Sweep: {spec.name}", ""]
    if spec.description:
        out += [spec.description, ""]
    out.append(
        f"Base scenario `{spec.base.name}`; {len(points)} points × {spec.trials} trial(s) × "
        f"{len(modes)} mode(s) ({', '.join(modes)}) = {len(rows)} runs, "
        f"{sum(r.get('status') != 'ok' for r in rows)} failed. Trial i uses the same seed at "
        "every point, so points differ only by the swept values."
    )
    out.append("")
    out += ["| axis | values |", "|---|---|"]
    for a in spec.axes:
        out.append(f"| `{a.path}` | {', '.join(_fmt(v) for v in a.values)}{_unit(a.path)} |")
    out += ["", findings.rstrip(), ""]
    out += ["## Per point", ""]
    by = {(r["point"], r["mode"]): r for r in summary}

    physics = any(r.get("true_coverage_mean") is not None for r in summary)
    primary = "true_coverage" if physics else "coverage"

    def mean_pm(r: dict[str, Any] | None, key: str = primary) -> str:
        if r is None or r.get(f"{key}_mean") is None:
            return "–"
        m, lo = r[f"{key}_mean"], r.get(f"{key}_ci_lo")
        return f"{100 * m:.1f}" + ("" if lo is None else f" ± {100 * (m - lo):.1f}")

    paths = list(spec.paths)
    label = "true cov." if physics else "cov."
    hdr = ["point", *[f"`{p}`" for p in paths], *[f"{m} {label} % (±95% CI)" for m in modes]]
    if physics:  # the swarm's claim and its false share, beside the truth
        hdr += [f"{m} claimed %" for m in modes] + [f"{m} false claimed %" for m in modes]
    if _both(modes):
        hdr += ["Δ (pp)", "p (MWU)", "p (Holm)", "A12", "W/L/T", "verdict"]
    out += ["| " + " | ".join(hdr) + " |", "|" + "---|" * len(hdr)]
    for p in points:
        cells = [str(p.index), *[_fmt(v) for _, v in p.values]]
        cells += [mean_pm(by.get((p.index, m))) for m in modes]
        if physics:
            cells += [mean_pm(by.get((p.index, m)), "coverage") for m in modes]
            cells += [mean_pm(by.get((p.index, m)), "false_claimed") for m in modes]
        if _both(modes):
            cells += _comparison_cells(by[(p.index, modes[0])])
        out.append("| " + " | ".join(cells) + " |")
    out.append("")
    if pngs:
        out += ["## Figures", ""]
        out += [f"- ![{n}]({n})" for n in pngs]
        out.append("")
        out.append(
            "Heatmaps: mean coverage over each pair of axes, averaged over the other axes; "
            "with both modes the third panel is adaptive − fixed (pp; red = adaptive better, "
            "* = pooled Mann–Whitney p < 0.05). Curves: mean coverage per axis value with the "
            "95% t-interval band; the lower panel is the paired difference with its band."
        )
        out.append("")
    out += _search_section(points, modes, by)
    fails = [r for r in rows if r.get("status") != "ok"]
    if fails:
        out += ["## Failed runs", ""]
        out += [
            f"- point {r['point']} trial {r['trial']} {r['mode']}: {r.get('error')}" for r in fails
        ]
        out.append("")
    return "\n".join(out) + "\n"


def _search_section(
    points: Sequence[SweepPoint], modes: Sequence[str], by: dict[tuple[int, str], dict[str, Any]]
) -> list[str]:
    """Per point and mode: C, time to 90 % (k/n reached) and, with people, the POD."""
    if not by or "coverage_factor_mean" not in next(iter(by.values())):
        return []
    people = any("pod_mean" in r for r in by.values())
    hdr = ["point", "mode", "C (±95% CI)", "time to 90% (s)", "reached 90%"]
    hdr += ["POD % (±95% CI)", "1 − e^(−C̄) %", "min(C̄, 1) %"] if people else []
    out = ["## Search-theory metrics", ""]
    out += [
        "C = swept area / free area; a time is the mean over the runs that reached the level. "
        "Figures: `pod_vs_c.png`, `time_to_coverage.png` (all points pooled).",
        "",
    ]
    out += ["| " + " | ".join(hdr) + " |", "|" + "---|" * len(hdr)]

    def pm(r: dict[str, Any], k: str, scale: float, fmt: str) -> str:
        m, lo = r.get(f"{k}_mean"), r.get(f"{k}_ci_lo")
        if m is None:
            return "–"
        return format(scale * m, fmt) + (
            "" if lo is None else f" ± {format(scale * (m - lo), fmt)}"
        )

    for p in points:
        for m in modes:
            r = by.get((p.index, m))
            if r is None:
                continue
            c = r.get("coverage_factor_mean")
            cells = [str(p.index), m, pm(r, "coverage_factor", 1.0, ".2f")]
            cells += [pm(r, "time_to_coverage_90_s", 1.0, ".0f")]
            cells += [f"{r.get('time_to_coverage_90_s_reached', 0)}/{r['n']}"]
            if people:
                cells += [pm(r, "pod", 100.0, ".1f")]
                cells += ["–" if c is None else f"{100 * (1 - math.exp(-c)):.1f}"]
                cells += ["–" if c is None else f"{100 * min(c, 1.0):.1f}"]
            out.append("| " + " | ".join(cells) + " |")
    out.append("")
    return out
