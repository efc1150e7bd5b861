"""Writes the measured tables of docs/results.md from the sweeps of scripts/results.sh.

Usage: results_table.py SWEEPS_DIR RESULTS_MD SEEDS

Everything between the lines "<!-- results:begin -->" and "<!-- results:end -->" of
RESULTS_MD is replaced; the rest of the file (the discussion) is kept. A configuration with no
sweep in SWEEPS_DIR keeps its row from RESULTS_MD as it was (scripts/results.sh's ONLY= on a
fresh machine, where the other configurations' sweeps of the last full run are not on disk:
right only if their controllers' runs are unchanged).
"""
import json
import pathlib
import sys

ROWS = [
    ("esc", "esc (baseline)"),
    ("nm-ssc", "nm-ssc"),
    ("nm-ssc-no-nc", "nm-ssc, no noise cancellation"),
    ("nm-ssc-liar-f1", "nm-ssc, 1 byzantine robot, F = 1"),
    ("nm-ssc-liar-f0", "nm-ssc, 1 byzantine robot, F = 0"),
    ("gradient", "gradient"),
    ("gradient-liar-f1", "gradient, 1 byzantine robot, F = 1"),
    ("gradient-liar-f0", "gradient, 1 byzantine robot, F = 0"),
]


def fmt(v, digits=2):
    return "–" if v is None else f"{v:.{digits}f}"


def old_rows(text):
    """The rows of the tables in `text`, keyed by (scenario, configuration label)."""
    rows, scen = {}, None
    for line in text.splitlines():
        if line.startswith("### "):
            scen = line[4:].split(" (")[0].strip()
        elif scen and line.startswith("| ") and not line.startswith("| configuration"):
            rows[(scen, line.split(" | ")[0][2:])] = line
    return rows


OLD = {}


# The untuned scenario files (criterion 5) and their roles, in table order; scripts/results.sh
# sweeps these names (`results_table.py --names`).
UNTUNED = [
    ("cluttered-4", "development set"),
    ("lamp-12", "development set"),
    ("offset-gaussian-5", "development set"),
    ("far-lamp-6", "held out, first set"),
    ("ring-9", "held out, first set"),
    ("tilted-5", "held out, second set"),
    ("wide-gauss-8", "held out, second set"),
    ("low-lamp-7", "held out, second set"),
    ("narrow-gauss-6", "held out, third set"),
    ("long-quad-10", "held out, third set"),
    ("corner-lamp-4", "held out, third set"),
    ("dim-gauss-7", "held out, fourth set"),
    ("wall-lamp-5", "held out, fourth set"),
    ("wide-quad-14", "held out, fourth set"),
    ("ring-lamp-6", "held out, fourth set"),
    ("bar-lamp-6", "held out, fifth set"),
    ("posts-gauss-9", "held out, fifth set"),
    ("ell-quad-5", "held out, fifth set"),
    ("drift-lamp-10", "held out, fifth set"),
    ("gate-lamp-7", "held out, sixth set"),
    ("slant-gauss-8", "held out, sixth set"),
    ("dark-quad-6", "held out, sixth set"),
    ("hook-lamp-6", "held out, seventh set"),
    ("fence-gauss-8", "held out, seventh set"),
    ("chicane-quad-7", "held out, seventh set"),
    ("posts-lamp-9", "held out, seventh set"),
    ("split-gauss-9", "held out, eighth set"),
    ("far-quad-12", "held out, eighth set"),
    ("stair-lamp-5", "held out, eighth set"),
    ("cove-gauss-7", "held out, eighth set"),
    ("notch-lamp-8", "held out, ninth set"),
    ("bay-quad-6", "held out, ninth set"),
    ("zigzag-gauss-10", "held out, ninth set"),
    ("pillar-lamp-4", "held out, ninth set"),
    ("ring-gauss-8", "held out, tenth set"),
    ("maze-lamp-6", "held out, tenth set"),
    ("far-disc-9", "held out, tenth set"),
    ("corner-quad-5", "held out, tenth set"),
    ("high-lamp-6", "held out, eleventh set"),
    ("ring-quad-7", "held out, eleventh set"),
    ("wide-lamp-9", "held out, eleventh set"),
    ("sharp-gauss-6", "held out, eleventh set"),
    ("far-gauss-7", "held out, twelfth set"),
    ("ring-lamp-10", "held out, twelfth set"),
    ("cup-quad-8", "held out, twelfth set"),
    ("bend-lamp-7", "held out, twelfth set"),
    ("wide-gauss-11", "held out, thirteenth set"),
    ("ring-quad-9", "held out, thirteenth set"),
    ("slot-lamp-6", "held out, thirteenth set"),
    ("drift-gauss-8", "held out, thirteenth set"),
    ("long-lamp-13", "held out, fourteenth set"),
    ("ring-gauss-7", "held out, fourteenth set"),
    ("twin-quad-6", "held out, fourteenth set"),
    ("dusk-gauss-9", "held out, fourteenth set"),
    ("ring-gauss-9", "held out, fifteenth set"),
    ("ring-quad-5", "held out, fifteenth set"),
    ("edge-gauss-8", "held out, fifteenth set"),
    ("gap-lamp-7", "held out, fifteenth set"),
]


def table(base, scen):
    lines = [
        f"### {scen}",
        "",
        "| configuration | runs | success rate | normalised time median (p90) [n] | "
        "time to source median s | consensus time median s | min pair distance m | "
        "collisions | obstacle collisions |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for key, label in ROWS:
        p = base / scen / key / "sweep.json"
        if not p.exists():
            if (scen, label) in OLD:
                lines.append(OLD[(scen, label)])
            continue
        s = json.loads(p.read_text())
        nt = s["normalised_time"]
        lines.append(
            f"| {label} | {s['runs']} | {fmt(s['success_rate'])} | "
            f"{fmt(nt['median'])} ({fmt(nt['p90'])}) [{nt['count']}] | "
            f"{fmt(s['time_to_source_s']['median'])} | {fmt(s['consensus_time_s']['median'])} | "
            f"{fmt(s['min_pair_distance_m'], 3)} | {s['collisions']} | {s['obstacle_collisions']} |"
        )
    return "\n".join(lines)


def main():
    base, md, seeds = pathlib.Path(sys.argv[1]), pathlib.Path(sys.argv[2]), sys.argv[3]
    if md.exists():
        begin, _, rest = md.read_text().partition("<!-- results:begin -->")
        OLD.update(old_rows(rest.partition("<!-- results:end -->")[0]))
    untuned_seeds = sys.argv[4] if len(sys.argv) > 4 else None
    body = [
        "<!-- results:begin -->",
        f"Measured by `scripts/results.sh` over seeds {seeds} (lockstep, release build). "
        "Success: every alive honest robot within the goal radius of the source (0.2 m in paper-3 and paper-7) from some time on to the "
        "end (30 s); normalised time = time to source × v_max / farthest start distance, over "
        "the successful runs only (n of them); min pair distance over all runs; collisions "
        "summed over all runs.",
        "",
        table(base, "paper-3"),
        "",
        table(base, "paper-7"),
    ]
    untuned = UNTUNED
    if untuned_seeds and any((base / u).exists() for u, _ in untuned):
        body += [
            "",
            "## Scenarios not tuned on",
            "",
            f"Seeds {untuned_seeds} of each scenario file in `scenarios/` (lockstep, release "
            "build); the same byzantine robot 2 as above. *Development set*: scenarios the "
            "controllers' generalisation was developed on (never the paper's); *held out*: "
            "written and frozen before any controller ran on them (fifteen sets, each written "
            "before the revision that first ran it). Each controller's rows are of the last "
            "revision that swept them over these seeds, which the text below the tables names; "
            "later revisions measured both controllers over seeds 1–100 (below).",
        ]
        for u, role in untuned:
            if (base / u).exists():
                body += ["", table(base, u).replace(f"### {u}", f"### {u} ({role})", 1)]
    body += [
        "<!-- results:end -->",
    ]
    text = md.read_text() if md.exists() else "# Results\n\n<!-- results:begin -->\n<!-- results:end -->\n"
    head, _, rest = text.partition("<!-- results:begin -->")
    _, _, tail = rest.partition("<!-- results:end -->")
    md.write_text(head + "\n".join(body) + tail)


if __name__ == "__main__":
    if sys.argv[1:] == ["--names"]:
        print(" ".join(name for name, _ in UNTUNED))
    else:
        main()
