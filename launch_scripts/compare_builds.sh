#!/usr/bin/env bash
# compare_builds.sh OLD_BIN_DIR NEW_BIN_DIR OUT_DIR
#
# Checks that two builds behave the same, number for number: runs the same cases with each set of
# release binaries (nash_coordinator, nash_generate, nash_sweep, nash_report, as they are in
# target/release) and compares what they write. Prints one line per case, `same` or
# `DIFFERENT: <file>: <first differing field or line>`, and exits 1 on any difference (2 on a bad
# command line).
#
#   bash launch_scripts/compare_builds.sh /work/baseline-bin target/release /tmp/cmp
#
# The cases, each run in process (no DDS):
#   - every shipped scenario (launch_scripts/scenarios/*.yaml), without figures;
#   - one of them again with its figures (SVG and PNG);
#   - generated games (nash_generate): random graphs of 10 and 40 players, seeds 1-3, and a grid
#     with a non-quadratic cost and the PI observer (the YAML each build writes is compared too);
#   - a small nash_sweep (2 x 2 points) and nash_report (the eight paper cases, with figures);
#   - bad_scenarios: some 200 scenario files, two shipped ones (on a 2 s horizon) with one thing
#     changed each (a line dropped, a number, a list, a field or a section changed or added),
#     mostly invalid: what each run says (stderr) and its exit code, exactly, and the outputs of
#     those that run.
# Each side runs in its own directory OUT_DIR/{old,new} on a copy of the same inputs, with
# relative paths, so that the paths written into the outputs are the same.
#
# What is compared: every file a case writes, byte for byte (trajectory.csv, the figures,
# report.md, the generated YAML), the exit code, stdout and stderr; except:
#   - summary.json is compared as JSON without the fields below;
#   - sweep.csv is compared as CSV without the columns below;
#   - nash_sweep's stdout without the timing of its last line;
#   - stderr without the time stamps of log lines (`2026-12-18T14:44:11.952704Z  WARN ...`).
# The fields and columns left out are those that depend on the wall clock: they differ between
# two runs of the SAME binary (found by running the old binaries twice):
WALL_CLOCK_FIELDS="wall_seconds steps_per_second rounds_per_second"
# - wall_seconds: the run's duration;
# - steps_per_second: steps / wall_seconds (summary.json, and a column of sweep.csv);
# - rounds_per_second: a distributed run's rounds / wall_seconds (null in process; left out so
#   that the list stays right if a distributed case is added).
set -uo pipefail

if [ $# -ne 3 ]; then
  echo "usage: $0 OLD_BIN_DIR NEW_BIN_DIR OUT_DIR" >&2
  exit 2
fi
REPO=$(cd "$(dirname "$0")/.." && pwd)
OUT=$(mkdir -p "$3" && cd "$3" && pwd)
declare -A BIN
for side in old new; do
  dir=$([ $side = old ] && echo "$1" || echo "$2")
  BIN[$side]=$(cd "$dir" 2>/dev/null && pwd) || { echo "$0: $dir: not a directory" >&2; exit 2; }
  for b in nash_coordinator nash_generate nash_sweep nash_report; do
    [ -x "${BIN[$side]}/$b" ] || { echo "$0: ${BIN[$side]}/$b: not an executable" >&2; exit 2; }
  done
done
command -v python3 >/dev/null || { echo "$0: python3 is needed to compare the JSON and CSV files" >&2; exit 2; }

# The generated games: name and nash_generate's arguments.
GENERATED=(
  "random_10_s1 --players 10 --graph random --seed 1"
  "random_10_s2 --players 10 --graph random --seed 2"
  "random_10_s3 --players 10 --graph random --seed 3"
  "random_40_s1 --players 40 --graph random --seed 1"
  "random_40_s2 --players 40 --graph random --seed 2"
  "random_40_s3 --players 40 --graph random --seed 3"
  "grid_9_exp_pi --players 9 --graph grid --dim 1 --cost exponential --observer pi --horizon 5"
)

# bad_scenarios DIR: writes the mutated scenario files into DIR (the same for both sides).
bad_scenarios() {
  python3 - "$REPO/launch_scripts/scenarios" "$1" <<'PY'
import os, re, sys

src, out = sys.argv[1], sys.argv[2]
os.makedirs(out, exist_ok=True)
# Targeted changes: (old, new) replacements, and sections appended.
REPLACE = [
    ("players: 5", "players: 1"), ("players: 5", "players: 2000"), ("players: 5", "players: 6"),
    ("dim: 2", "dim: 0"), ("dim: 2", "dim: 200"), ("dim: 2", "dim: 1"),
    ("observer: rise", "observer: pi"), ("observer: rise", "observer: gradient"),
    ("observer: pi", "observer: rise"), ("observer: pi", "observer: gradient"), ("observer: pi", "observer: ESO"),
    ("edges: [[1, 2]", "edges: [[1, 1]"), ("edges: [[1, 2]", "edges: [[1, 7]"), ("edges: [[1, 2]", "edges: [[0, 2]"),
    ("edges: [[1, 2]", "edges: [{between: [1, 2], a: -1}"), ("edges: [[1, 2]", "edges: [{between: [1, 2], a: 2}"),
    ("[[1, 2], [2, 3], [3, 4], [4, 5], [5, 1]]", "[[1, 2], [2, 3], [4, 5]]"),
    ("{from: 0.01, to: 2.0}", "{from: 3, to: 2}"), ("{from: 0.01, to: 2.0}", "{from: .nan, to: 2}"),
    ("{from: 0.01, to: 2.0}", "{from: 0.01, to: 2.0, links: [[1, 3]]}"),
    ("{from: 0.01, to: 2.0}", "{from: 0.01, to: 2.0, links: [[1, 9]]}"),
    ("{from: 0.01, to: 2.0}", "{from: 0.01, to: 2.0, links: [[1, 2]]}"),
    ("method: rk4", "method: rk5"), ("method: rk4", "method: euler"),
    ("dt: 0.001", "dt: 0.0007"), ("dt: 0.001", "dt: 0"), ("dt: 0.001", "dt: 1e-12"),
    ("horizon: 2", "horizon: 1e9"), ("horizon: 2", "horizon: -2"), ("horizon: 2", "horizon: 2000000"),
    ("output_every: 0.01", "output_every: 0.0105"), ("output_every: 0.01", "output_every: 0.0001"),
    ("output_every: 0.01", "output_every: 1e-9"), ("period: 6.283185307179586", "period: -1"),
    ("theta: 20", "theta: 0"), ("theta: 20", "theta: -1"),
    ("sigma: 200", "sigma: .inf"), ("k1: 2", "k1: [2, 2, 2, 2]"), ("k1: 2", "k1: [2, 2, 2, 2, 0]"),
    ("k2: 1", "k2: [1, 1, 1, 1, 1]"), ("ks: 50", "ks: [50, 50, 50, 50, 50, 50]"), ("beta: 30", "beta: [30, 30, 30, 30, -1]"),
    ("  c: 50\n", "  c: 50\n  sigma: 1\n"), ("  k2: 1\n", "  k2: 1\n  beta: 1\n"),
    ("strategy:\n", "strategy:\n  theta_bar: [[1, 1], [1, 1]]\n"),
    ("strategy:\n", "strategy:\n  theta_bar: [[1, 1, 1, 1, 1], [1, 1, 1, 1, 1], [1, 1, 0, 1, 1], [1, 1, 1, 1, 1], [1, 1, 1, 1, 1]]\n"),
    ("strategy:\n", "strategy:\n  theta_bar: [[1, 1, 1, 1, 1], [1, 2, 1, 1, 1], [1, 1, 1, 1, 1], [1, 1, 1, 1, 1], [1, 1, 1, 1, 1]]\n"),
    ("costs:\n", "initial_estimates: [[0, 0]]\ncosts:\n"),
    ("costs:\n", "initial_estimates: [[0], [0], [0], [0], [0]]\ncosts:\n"),
    ("costs:\n", "initial_estimates: " + str([[0.0] * 10] * 4 + [[0.0] * 9 + [float("nan")]]).replace("nan", ".nan") + "\ncosts:\n"),
    ("costs:\n", "initial_estimates: " + str([[1.0] * 10] * 5) + "\ncosts:\n"),
    ("  - connectivity: {r_ii: 2,", "  - formula: \"x21^2\"\n    connectivity: {r_ii: 2,"),
    ("  - connectivity: {r_ii: 2,", "  - {}\n  - connectivity: {r_ii: 2,"),
    ("{r_ii: 2,", "{r_ii: [[2, 0], [0, 2]],"), ("{r_ii: 2,", "{r_ii: [[2, 0], [0]],"), ("{r_ii: 2,", "{r_ii: .nan,"),
    ("r_i: [2, 2]", "r_i: [2]"), ("r_i: [2, 2]", "r_i: [2, .inf]"), ("b_i: 2", "b_i: .nan"),
    ("coupling: [{player: 3, c: 1}]", "coupling: [{player: 2, c: 1}]"),
    ("coupling: [{player: 3, c: 1}]", "coupling: [{player: 3, c: 1}, {player: 3, c: 1}]"),
    ("coupling: [{player: 3, c: 1}]", "coupling: [{player: 3, c: 0}]"),
    ("coupling: [{player: 3, c: 1}]", "coupling: [{player: 8, c: 1}]"),
    ('"sin(t)"', '"sin("'), ('"sin(t)"', '"foo(t)"'), ('"sin(t)"', '"x99"'), ('"sin(t)"', '"x3"'),
    ('"x21"', '"t"'), ('"x21"', '"x2_1 + x5_2"'), ('"sin(t)", "sin(t)", ', ''),
    ("x11^2 + x12^2", "t + x11^2"), ("x11^2 + x12^2", "abs(x11) + x12^2"), ("10*exp(x11)", "exp(exp(exp(x11)))"),
    ("x11^2 + x12^2", "x11^2 +* x12^2"), ("x11^2 + x12^2", "sqrt(x11)^3 + x12^2"),
    ("name: example", "nme: example"), ("name: example", "self_estimate: literal\nname: example"),
    ("name: example", "self_estimate: guessed\nname: example"),
]
APPEND = [
    "realtime: {rate: 0.5}", "realtime: {rate: [500, 500]}", "realtime: {rate: [500, 500, 500, 500, 1e6]}",
    "realtime: {rate: [200, 300, 400, 500, 600], measurement_rate: 2000, staleness: 0.1, hold: 1}",
    "realtime: {measurement_rate: 1e7}", "realtime: {staleness: 0}", "realtime: {hold: -1}", "realtime: {rates: 1}",
    "communication: {outages: [{from: 1, to: 2}]}", "plant: {unmodeled: []}", "graph: {edges: []}",
]
NUMBER = re.compile(r"(?<![\w.])-?[0-9]+(\.[0-9]+)?(e-?[0-9]+)?")
seen = set()
for base_name in ["example1_rise_loss", "example2_pi"]:
    base = open(os.path.join(src, base_name + ".yaml")).read().replace("horizon: 20", "horizon: 2")
    variants = []
    lines = base.split("\n")
    for i, line in enumerate(lines):
        if not line.strip() or line.startswith("#"):
            continue
        variants.append("\n".join(lines[:i] + lines[i + 1:]))
        m = NUMBER.search(line, line.find(":") + 1 if ":" in line else 0)
        for v in ["0", "-1", "1e999", "2.5"] if m else []:
            variants.append("\n".join(lines[:i] + [line[:m.start()] + v + line[m.end():]] + lines[i + 1:]))
        if "]" in line and "," in line:
            k = line.rfind(",")
            variants.append("\n".join(lines[:i] + [line[:k] + line[line.find("]", k):]] + lines[i + 1:]))
    variants += [base.replace(a, b, 1) for a, b in REPLACE if a in base]
    variants += [base + a + "\n" for a in APPEND]
    for v in variants:
        if v not in seen:
            seen.add(v)
            with open(os.path.join(out, f"{len(seen):03}.yaml"), "w") as f:
                f.write(v)
PY
}

# run CASE CMD...: runs CMD in the case's directory runs/CASE (the current directory is the
# side's), keeping its stdout, stderr and exit code there.
run() {
  local case=$1
  shift
  mkdir -p "runs/$case"
  (cd "runs/$case" && "$@" >stdout 2>stderr; echo $? >rc)
}

# side SIDE: every case, with SIDE's binaries, in OUT/SIDE.
side() {
  local s=$1 b=${BIN[$1]}
  rm -rf "${OUT:?}/$s"
  mkdir -p "$OUT/$s/scenarios"
  cp "$REPO"/launch_scripts/scenarios/*.yaml "$OUT/$s/scenarios/"
  cd "$OUT/$s" || exit 2
  for f in scenarios/*.yaml; do
    local n
    n=$(basename "$f" .yaml)
    # Robot scenarios (plant.external) run on robots, not in process.
    grep -qE '^[[:space:]]+external:' "$f" && continue
    run "$n" "$b/nash_coordinator" --scenario "../../$f" --in-process --out out --no-plots --quiet
  done
  run example1_rise_figures "$b/nash_coordinator" --scenario ../../scenarios/example1_rise.yaml --in-process --out out --quiet
  for g in "${GENERATED[@]}"; do
    # shellcheck disable=SC2086 # the arguments are split on purpose
    set -- $g
    local n=$1
    shift
    run "$n" "$b/nash_generate" "$@" --out game.yaml
    run "$n/run" "$b/nash_coordinator" --scenario ../game.yaml --in-process --out out --no-plots --quiet
  done
  run sweep "$b/nash_sweep" --scenario ../../scenarios/example1_pi.yaml --param strategy.sigma=50,200 \
    --param integration.dt=0.001,0.002 --out out --threads 2
  run report "$b/nash_report" --scenarios ../../scenarios --out out --threads 2
  cp -r "$OUT/bad" bad
  mkdir -p runs/bad_scenarios
  (
    cd runs/bad_scenarios || exit 2
    for f in ../../bad/*.yaml; do
      n=$(basename "$f" .yaml)
      "$b/nash_coordinator" --scenario "$f" --in-process --out "out/$n" --no-plots --quiet >"$n.stdout" 2>"$n.stderr"
      echo $? >"$n.rc"
    done
    echo 0 >rc
  )
}

start=$(date +%s)
rm -rf "$OUT/bad"
bad_scenarios "$OUT/bad"
side old
side new
echo "ran both builds in $(($(date +%s) - start)) s; comparing $OUT/old with $OUT/new"

WALL_CLOCK_FIELDS="$WALL_CLOCK_FIELDS" python3 - "$OUT/old/runs" "$OUT/new/runs" <<'EOF'
import csv, json, os, re, sys

old_root, new_root = sys.argv[1], sys.argv[2]
ignored = set(os.environ["WALL_CLOCK_FIELDS"].split())


def files(d):
    """The files below d, relative to it, sorted."""
    out = []
    for root, _, names in os.walk(d):
        out += [os.path.relpath(os.path.join(root, n), d) for n in names]
    return sorted(out)


def first_json_difference(a, b, path=""):
    """The path of the first field where a and b differ (wall-clock fields left out), or None."""
    if isinstance(a, dict) and isinstance(b, dict):
        for k in list(a) + [k for k in b if k not in a]:
            if k in ignored:
                continue
            if k not in a or k not in b:
                return f"{path}{k}: only in {'old' if k in a else 'new'}"
            d = first_json_difference(a[k], b[k], f"{path}{k}.")
            if d:
                return d
        return None
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return f"{path.rstrip('.')}: {len(a)} items, new {len(b)}"
        for i, (x, y) in enumerate(zip(a, b)):
            d = first_json_difference(x, y, f"{path.rstrip('.')}[{i}].")
            if d:
                return d
        return None
    # Numbers as the text of the file: 1.0 and 1 are the same JSON number but not the same output.
    if type(a) is not type(b) or a != b:
        return f"{path.rstrip('.')}: {a!r}, new {b!r}"
    return None


def first_line_difference(a, b):
    la, lb = a.split(b"\n"), b.split(b"\n")
    for i, (x, y) in enumerate(zip(la, lb)):
        if x != y:
            x, y = x.decode(errors="replace"), y.decode(errors="replace")
            return f"line {i + 1}: {x[:80]!r}, new {y[:80]!r}"
    return f"{len(la)} lines, new {len(lb)}"


def without_columns(text):
    rows = list(csv.reader(text.decode().splitlines()))
    keep = [i for i, h in enumerate(rows[0]) if h not in ignored] if rows else []
    return "\n".join(",".join(r[i] for i in keep if i < len(r)) for r in rows).encode()


def compare(rel, a, b):
    """None if old bytes a and new bytes b are the same output, else what differs."""
    name = os.path.basename(rel)
    if name == "summary.json":
        try:
            return first_json_difference(json.loads(a), json.loads(b))
        except ValueError as e:
            return f"not JSON ({e})"
    if name == "sweep.csv":
        a, b = without_columns(a), without_columns(b)
    if rel == "stdout" and b"runs in" in a:
        # nash_sweep's last line: "4 runs in 0.3 s (14.7 cases/s); ...".
        timing = re.compile(rb"runs in [0-9.]+ s \([0-9.]+ cases/s\)")
        a, b = timing.sub(b"runs in - s", a), timing.sub(b"runs in - s", b)
    if name.endswith("stderr"):
        stamp = re.compile(rb"^[0-9]{4}-[0-9]{2}-[0-9]{2}T[0-9:.]+Z ", re.M)
        a, b = stamp.sub(b"<time> ", a), stamp.sub(b"<time> ", b)
    if a == b:
        return None
    if name.endswith((".png",)) or b"\0" in a[:4096]:
        return f"differs (binary, {len(a)} bytes, new {len(b)})"
    return first_line_difference(a, b)


def cases(root):
    """The cases: each directory below root with an rc file."""
    return sorted(os.path.relpath(r, root) for r, _, names in os.walk(root) if "rc" in names)


different = 0
for case in sorted(set(cases(old_root)) | set(cases(new_root))):
    o, n = os.path.join(old_root, case), os.path.join(new_root, case)
    nested = set(cases(o)) - {"."}
    own = lambda d: [f for f in files(d) if not any(f.startswith(c + os.sep) for c in nested)]
    fo, fn = own(o), own(n)
    verdict = None
    if fo != fn:
        only = sorted(set(fo) ^ set(fn))
        verdict = f"{only[0]}: only in {'old' if only[0] in fo else 'new'}" if only else "files differ"
    else:
        for rel in fo:
            with open(os.path.join(o, rel), "rb") as x, open(os.path.join(n, rel), "rb") as y:
                d = compare(rel, x.read(), y.read())
            if d:
                verdict = f"{rel}: {d}"
                break
    rc = open(os.path.join(o, "rc")).read().strip() if os.path.exists(os.path.join(o, "rc")) else "?"
    label = f"{case} ({len(fo)} files, exit {rc})"
    if verdict:
        different += 1
        print(f"{label:<48} DIFFERENT: {verdict}")
    else:
        print(f"{label:<48} same")
print(f"{different} case(s) different" if different else "all cases the same")
sys.exit(1 if different else 0)
EOF
