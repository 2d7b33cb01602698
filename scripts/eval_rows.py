"""Finding rows in `evaluate --out` folders, for the scripts that compare them (compare_evals.py,
plot_fidelity.py, plot_lip_opening.py).

A spec is LABEL=EVAL_DIR[:ROW]. ROW names a row of EVAL_DIR/results.json; without one, the folder's
one trained run (the row that is neither zero, phoneme_mean nor a diagnostic RUN/SUFFIX); `run` and
`run/SUFFIX` stand for that run and its diagnostic rows. Every problem is one `error: ...` exit.
"""
import json
import os
import sys

BASELINES = ("zero", "phoneme_mean", "phoneme_mean_unstressed")


def fail(msg):
    sys.exit("error: " + msg)


def load_results(eval_dir):
    """EVAL_DIR/results.json as a dict, and its path."""
    path = os.path.join(eval_dir, "results.json")
    try:
        with open(path) as f:
            return json.load(f), path
    except (OSError, ValueError) as e:
        fail("%s: %s" % (path, e))


def resolve_row(results, row, path, spec=None):
    """The row's name in results["methods"]: `row` itself, or `run[/SUFFIX]` made the run's."""
    runs = [m for m in results["methods"] if "/" not in m and m not in BASELINES]
    if row is None or row == "run" or row.startswith("run/"):
        if len(runs) != 1:
            fail("%s: %d trained runs (%s); name the row as %s:ROW" % (path, len(runs), ", ".join(runs),
                                                                     spec or "EVAL_DIR"))
        row = runs[0] + (row[3:] if row else "")
    if row not in results["methods"]:
        fail("%s: no row %r (rows: %s)" % (path, row, ", ".join(results["methods"])))
    return row


def parse_spec(spec):
    """LABEL=EVAL_DIR[:ROW] -> (label, eval_dir, row or None)."""
    if "=" not in spec:
        fail("%s: expected LABEL=EVAL_DIR[:ROW]" % spec)
    label, rest = spec.split("=", 1)
    row = None
    if ":" in rest:
        rest, row = rest.rsplit(":", 1)
    return label, rest, row


def mm_per_unit(results):
    """The rig's millimetres per unit (1 when the rig has none)."""
    return (results.get("units") or {}).get("mm_per_unit") or 1.0
