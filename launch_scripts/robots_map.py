#!/usr/bin/env python3
"""Measures Example 1 on the MuJoCo robots (docs/robots.md): RISE, PI and the gradient baseline
(`observer: gradient`), on the shipped robots and on heavier ones, weaker actuators and wind,
each a real run of launch_scripts/run.sh (one after the other: they run in real time). Prints a
markdown table of the band over the last 10 % of the run, the time to 0.05, how the run ended,
and the control loop's timing, and writes it as JSON beside (--out DIR/map.json).

Usage: robots_map.py [--out DIR] [--only rise,pi,gradient] [--cases nominal,mass3,...]
"""
import argparse
import json
import os
import re
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
CASES = {
    "nominal": "",
    "nominal_again": "",
    "mass1/3": "--mass-scale 0.3333",
    "mass3": "--mass-scale 3",
    "mass10": "--mass-scale 10",
    "gain0.3": "--gain-scale 0.3",
    "gain0.1": "--gain-scale 0.1",
    "wind5": "--wind 5,0",
    "gust10": "--gust 10,1",
}


def scenario(strategy, tmp):
    """The shipped robot scenario of `strategy`; the gradient baseline is RISE's file without
    its observer (the same game, gains aside)."""
    if strategy != "gradient":
        return os.path.join(HERE, "scenarios", f"example1_{strategy}_mujoco.yaml")
    src = open(os.path.join(HERE, "scenarios", "example1_rise_mujoco.yaml")).read()
    src = src.replace("name: example1_rise_mujoco", "name: example1_gradient_mujoco")
    src = re.sub(r"strategy:\n(  .*\n)+", "strategy:\n  observer: gradient\n  theta: 20\n", src)
    path = os.path.join(tmp, "example1_gradient_mujoco.yaml")
    open(path, "w").write(src)
    return path


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--out", default=os.path.join(HERE, "..", "out", "robots_map"))
    p.add_argument("--only", default="rise,pi,gradient")
    p.add_argument("--cases", default=",".join(CASES))
    a = p.parse_args()
    os.makedirs(a.out, exist_ok=True)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for case in a.cases.split(","):
            for strategy in a.only.split(","):
                out = os.path.join(a.out, f"{strategy}_{case.replace('/', '_')}")
                cmd = ["bash", os.path.join(HERE, "run.sh"), scenario(strategy, tmp), "--out", out]
                if CASES[case]:
                    cmd += ["--robot-args", CASES[case]]
                r = subprocess.run(cmd, capture_output=True, text=True)
                row = {"strategy": strategy, "case": case, "robot_args": CASES[case], "exit": r.returncode}
                try:
                    s = json.load(open(os.path.join(out, "summary.json")))
                    rob = json.load(open(os.path.join(out, "robots.json")))
                    rt = s.get("realtime") or {}
                    row.update(
                        band=s["ne_error_max_last_10pct"],
                        final=s["ne_error_final"],
                        t005=s["time_to_0_05"],
                        failure=s["failure"],
                        pose_age_p99_ms=1e3 * ((rt.get("age_measurement") or {}).get("p99") or float("nan")),
                        overruns=sum(x.get("timer_overruns", 0) for x in rt.get("players", [])),
                        behind_max_ms=1e3 * rob["behind_max_s"],
                        command_gap_max_ms=1e3 * max(rob["command_gap_max_s"]),
                    )
                except (OSError, KeyError, ValueError) as e:
                    row["failure"] = f"no summary: {e}; {r.stderr[-300:]}"
                rows.append(row)
                print(json.dumps(row), file=sys.stderr, flush=True)
    json.dump(rows, open(os.path.join(a.out, "map.json"), "w"), indent=2)
    print("| case | strategy | band over last 10 % | time to 0.05 | exit | pose age p99 | ticks missed | physics behind (max) | command gap (max) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        f = lambda k, fmt: (fmt % r[k]) if isinstance(r.get(k), (int, float)) and r.get(k) is not None else "–"
        end = "0" if r["exit"] == 0 else f"{r['exit']}: {(r.get('failure') or '')[:60]}"
        print(f"| {r['case']} | {r['strategy']} | {f('band', '%.2e')} | {f('t005', '%.2f s')} | {end} | {f('pose_age_p99_ms', '%.1f ms')} | {f('overruns', '%d')} | {f('behind_max_ms', '%.0f ms')} | {f('command_gap_max_ms', '%.0f ms')} |")


if __name__ == "__main__":
    main()
