"""Issue 14, item 2's stability check of training runs, from their metrics.csv.

For every run directory given (a sweep's runs/<variant>/seed-<s>/), one row:
env steps, the training success rate (window of the last 100 episodes) at
the end, the first update where it reached 0.9, the lowest value after that
(the goal: never below 0.9 again), the lowest value in the last 10 % of
training, the learning-rate range and the policy entropy at the start and
end. Markdown on stdout.

  python3 experiments/stability.py experiments/long_run/runs/*/seed-*
"""
import csv
import pathlib
import sys


def row(run):
    rows = list(csv.DictReader(open(run / "metrics.csv")))
    if not rows:
        return None
    succ = [float(r["success_rate"]) for r in rows]
    lr = [float(r["lr"]) for r in rows]
    first = next((i for i, s in enumerate(succ) if s >= 0.9), None)
    after = min(succ[first:]) if first is not None else float("nan")
    tail = succ[int(0.9 * len(succ)):]
    return {
        "run": f"{run.parent.name}/{run.name}",
        "env steps": rows[-1]["env_steps"],
        "final success": f"{succ[-1]:.2f}",
        "first >= 0.9 at": rows[first]["env_steps"] if first is not None else "never",
        "min after": f"{after:.2f}",
        "min, last 10 %": f"{min(tail):.2f}",
        "lr range": f"{min(lr):.1e} – {max(lr):.1e}",
        "entropy start → end": f"{float(rows[0]['entropy']):.2f} → {float(rows[-1]['entropy']):.2f}",
    }


def main(args):
    out = [r for r in (row(pathlib.Path(a)) for a in args) if r]
    if not out:
        sys.exit("stability.py: no metrics.csv with rows in the given run directories")
    keys = list(out[0])
    print("| " + " | ".join(keys) + " |")
    print("|" + "---|" * len(keys))
    for r in out:
        print("| " + " | ".join(str(r[k]) for k in keys) + " |")


if __name__ == "__main__":
    main(sys.argv[1:])
