"""Two variants of a sweep compared on one per-seed metric of its results.csv: the
Mann-Whitney U statistic and its exact two-sided p-value (over every split of the pooled
seeds into two groups of the same sizes, counted by the first group's sum of midranks,
ties counted as half), with each variant's
seeds, median and range. One results.csv row per (variant, seed); rows of other
evaluation models are ignored unless --eval-model picks one. Markdown on stdout.

  python3 experiments/rank_test.py experiments/nav_d9_in42/results.csv fast_int16 d9_in42_int16 jerk
  python3 experiments/rank_test.py A.csv:fast_int16 B.csv:fast_int8 jerk   # variants of two sweeps
"""
import argparse
import csv
import statistics


def values(spec, default_csv, metric, eval_model):
    path, _, variant = spec.rpartition(":")
    path = path or default_csv
    rows = [r for r in csv.DictReader(open(path)) if r["variant"] == variant]
    if eval_model:
        rows = [r for r in rows if r["eval_model"] == eval_model]
    if not rows:
        raise SystemExit(f"{path}: no rows of variant {variant!r}")
    seeds = sorted({r["seed"] for r in rows})
    if len(seeds) != len(rows):
        raise SystemExit(f"{path}: variant {variant!r} has several rows per seed (pass --eval-model)")
    by_seed = {int(r["seed"]): float(r[metric]) for r in rows}
    return f"{variant} ({path})", by_seed


def u_statistic(a, b):
    """U of `a`: pairs (x in a, y in b) with x > y, ties as 1/2."""
    return sum(1.0 if x > y else 0.5 if x == y else 0.0 for x in a for y in b)


def exact_tail(pooled, n1, u, mean_u):
    """(splits at least as extreme as `u`, all splits) of the pooled values into
    groups of n1 and the rest, counted exactly: U = R − n1(n1 + 1)/2 with R the
    first group's sum of midranks (ties counted as half), so the splits are
    counted by that sum — ways[k][s], the subsets of k pooled values whose
    doubled midranks (integers) sum to s."""
    order = sorted(pooled)
    doubled = [2 * order.index(x) + order.count(x) + 1 for x in pooled]  # 2 × midrank (1-based)
    ways = [dict() for _ in range(n1 + 1)]
    ways[0][0] = 1
    for r in doubled:
        for k in range(n1, 0, -1):
            for s, c in ways[k - 1].items():
                ways[k][s + r] = ways[k].get(s + r, 0) + c
    total = sum(ways[n1].values())
    extreme = sum(c for s, c in ways[n1].items() if abs(s / 2 - n1 * (n1 + 1) / 2 - mean_u) >= abs(u - mean_u) - 1e-9)
    return extreme, total


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("csv", help="results.csv (the default file of variants given without a path)")
    p.add_argument("a", help="variant, or path:variant")
    p.add_argument("b", help="variant, or path:variant")
    p.add_argument("metric", help="results.csv column, e.g. jerk, d_geo_true, s_nav_literal")
    p.add_argument("--eval-model", default=None)
    args = p.parse_args()
    na, va = values(args.a, args.csv, args.metric, args.eval_model)
    nb, vb = values(args.b, args.csv, args.metric, args.eval_model)
    a, b = list(va.values()), list(vb.values())
    u = u_statistic(a, b)
    mean_u = len(a) * len(b) / 2
    pooled = a + b
    extreme, total = exact_tail(pooled, len(a), u, mean_u)
    print(f"Metric `{args.metric}`{' on ' + args.eval_model if args.eval_model else ''}: {na} against {nb}.\n")
    print("| variant | seeds | values by seed | median | min – max |")
    print("|---|---|---|---|---|")
    for name, v in ((na, va), (nb, vb)):
        vals = ", ".join(f"{s}: {x:.4g}" for s, x in sorted(v.items()))
        print(f"| {name} | {len(v)} | {vals} | {statistics.median(v.values()):.4g} | {min(v.values()):.4g} – {max(v.values()):.4g} |")
    print(f"\nMann-Whitney U (pairs where the first variant's value is larger, ties 1/2) = {u:g} of {len(a) * len(b)}; "
          f"exact two-sided p = {extreme}/{total} = {extreme / total:.4f} (all {total} splits of the {len(pooled)} seeds).")


if __name__ == "__main__":
    main()
