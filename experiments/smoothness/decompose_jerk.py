#!/usr/bin/env python3
"""Decompose the jerk index J (src/eval.rs `jerk`) of recorded tip trajectories
into an axial part (along the direction of motion) and a lateral part
(steering), and summarise the inferred axial command.

For every 4-point window (uniform dt = 0.1 s, as in eval.rs) the jerk vector is
j = 6 * third divided difference = (x3 - 3 x2 + 3 x1 - x0) / dt^3. With the unit
tangent T = (x2 - x1)/|x2 - x1| of the middle interval:
  J_ax  = mean |j . T|          (speed changes along the path)
  J_lat = mean |j - (j . T) T|  (changes of direction: steering)
so J = mean |j| = mean sqrt(j_ax^2 + j_lat^2).
Also: J_s = jerk of the scalar arc length s(t) (speed profile alone), and the
axial command inferred from the step length, a_z = (|dx|/dt - v_fwd)/v_axial
(v_fwd = 15, v_axial = 5 mm/s; exact while the gate is open and nothing blocks).

Usage: decompose_jerk.py EVAL_JSON...   (uses trajectories[*] of each file)
"""
import json
import math
import sys

DT = 0.1


def sub(a, b):
    return [a[i] - b[i] for i in range(3)]


def dot(a, b):
    return sum(a[i] * b[i] for i in range(3))


def norm(a):
    return math.sqrt(dot(a, a))


def mean(xs):
    return sum(xs) / len(xs) if xs else float("nan")


def decompose(p):
    if len(p) < 4:
        return None
    J, JA, JL, JS = [], [], [], []
    step = [norm(sub(p[i + 1], p[i])) for i in range(len(p) - 1)]
    s = [0.0]
    for d in step:
        s.append(s[-1] + d)
    for i in range(len(p) - 3):
        j = [(p[i + 3][k] - 3 * p[i + 2][k] + 3 * p[i + 1][k] - p[i][k]) / DT**3 for k in range(3)]
        mid = sub(p[i + 2], p[i + 1])
        n = norm(mid)
        T = [m / n for m in mid] if n > 1e-9 else [0.0, 0.0, 0.0]
        ja = dot(j, T)
        jl = norm([j[k] - ja * T[k] for k in range(3)])
        J.append(norm(j))
        JA.append(abs(ja))
        JL.append(jl)
        JS.append(abs(s[i + 3] - 3 * s[i + 2] + 3 * s[i + 1] - s[i]) / DT**3)
    az = [max(-1.0, min(1.0, (d / DT - 15.0) / 5.0)) for d in step]
    turn = []
    for i in range(len(p) - 2):
        a, b = sub(p[i + 1], p[i]), sub(p[i + 2], p[i + 1])
        c = dot(a, b) / max(norm(a) * norm(b), 1e-12)
        turn.append(math.degrees(math.acos(max(-1.0, min(1.0, c)))))
    dstep = [abs(step[i + 1] - step[i]) for i in range(len(step) - 1)]
    ts = sorted(turn)
    return dict(
        J=mean(J), J_ax=mean(JA), J_lat=mean(JL), J_s=mean(JS),
        step_mean=mean(step), az_mean=mean(az),
        az_flip=mean([1.0 if x > 0.5 else 0.0 for x in dstep]),
        turn_mean=mean(turn), turn_p90=ts[int(0.9 * (len(ts) - 1))], n=len(p),
    )


def main():
    keys = ["J", "J_ax", "J_lat", "J_s", "step_mean", "az_mean", "az_flip", "turn_mean", "turn_p90", "n"]
    print("file," + ",".join(keys) + ",J_eval_ep0")
    for f in sys.argv[1:]:
        d = json.load(open(f))
        for k, traj in enumerate(d.get("trajectories", [])):
            r = decompose(traj)
            if r is None:
                continue
            je = d["episodes"][k]["jerk_mm_s3"] if k < len(d["episodes"]) else float("nan")
            print(f + (f"#{k}" if k else "") + "," + ",".join(
                f"{r[x]:.3f}" if isinstance(r[x], float) else str(r[x]) for x in keys) + f",{je:.3f}")


if __name__ == "__main__":
    main()
