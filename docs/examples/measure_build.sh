#!/usr/bin/env bash
# The README's two set-up commands, timed from a fresh clone, as a new user runs them; writes
# docs/data/build.json (docs/performance.md, "Build and install").
#
#   bash docs/examples/measure_build.sh [COMMIT] [OUT.json]
#
# COMMIT (default HEAD) is cloned into a temporary folder.  Command 1 (install and the paper's run),
# then command 2 (the test extras and the whole suite) in the same clone, each under /usr/bin/time -v:
# wall time, user and system CPU, and the largest resident set of any process it ran (a compiler,
# as a rule).  The compile itself is read off the inner build's ninja log: the wall time of the
# build and of each translation unit, and whether command 2 compiled anything again.
# pip's cache is whatever this machine holds (warm after a first run); the machine should be idle.
set -euo pipefail
here="$(cd "$(dirname "$0")/../.." && pwd)"
commit="${1:-HEAD}"
out="${2:-$here/docs/data/build.json}"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
git clone -q "$here" "$work/clone"
cd "$work/clone"
git checkout -q "$commit"
readme_command() {  # the README Quickstart's n-th set-up command, verbatim
  python3 - "$1" <<'EOF'
import sys
quick = open("README.md").read().split("## Quickstart", 1)[1].split("\n## ", 1)[0]
print([ln for ln in quick.splitlines() if ln.startswith("python3 -m venv")][int(sys.argv[1])])
EOF
}
cmd1="$(readme_command 0)"
cmd2="$(readme_command 1)"
/usr/bin/time -v -o "$work/t1" bash -c "$cmd1" > "$work/log1" 2>&1
cp build/*/native-*/.ninja_log "$work/ninja1"
/usr/bin/time -v -o "$work/t2" bash -c "$cmd2" > "$work/log2" 2>&1 || true
cp build/*/native-*/.ninja_log "$work/ninja2"
python3 - "$work" "$out" "$commit" "$cmd1" "$cmd2" <<'EOF'
import json, re, sys, datetime, os, subprocess
work, out, commit, cmd1, cmd2 = sys.argv[1:]

def timing(path):
    text = open(path).read()
    get = lambda label: re.search(re.escape(label) + r":\s*(.+)", text).group(1).strip()
    h, m, s = (["0"] + get("Elapsed (wall clock) time (h:mm:ss or m:ss)").split(":"))[-3:]
    return {"wall_s": round(3600 * float(h) + 60 * float(m) + float(s), 1), "user_s": float(get("User time (seconds)")),
            "system_s": float(get("System time (seconds)")),
            "peak_rss_mb": round(int(get("Maximum resident set size (kbytes)")) / 1024, 0),
            "exit_status": int(get("Exit status"))}

def ninja(path, skip=0):
    rows = [ln.split("\t") for ln in open(path).read().splitlines()[1:]]
    rows = rows[skip:]
    objs = {r[3]: (int(r[1]) - int(r[0])) / 1000 for r in rows if r[3].endswith(".o")}
    wall = (max(int(r[1]) for r in rows) - min(int(r[0]) for r in rows)) / 1000 if rows else 0.0
    return rows, objs, wall

rows1, objs1, wall1 = ninja(f"{work}/ninja1")
rows2, objs2, _ = ninja(f"{work}/ninja2", skip=len(rows1))
log2 = open(f"{work}/log2").read()
m = re.search(r"(\d+) passed.* in ([\d.]+)s", log2)
sha = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip()
data = {"date": datetime.date.today().isoformat(), "commit": sha, "cpus": os.cpu_count(),
        "command_1": {"command": cmd1, **timing(f"{work}/t1"), "compile_wall_s": wall1,
                      "translation_units_s": dict(sorted(objs1.items(), key=lambda kv: -kv[1]))},
        "command_2": {"command": cmd2, **timing(f"{work}/t2"), "recompiled_units": sorted(objs2),
                      "tests_passed": int(m.group(1)) if m else None, "pytest_s": float(m.group(2)) if m else None}}
json.dump(data, open(out, "w"), indent=1)
print(json.dumps({k: {kk: vv for kk, vv in v.items() if kk != "translation_units_s"} if isinstance(v, dict) else v
                  for k, v in data.items()}, indent=1))
EOF
