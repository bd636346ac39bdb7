#!/usr/bin/env bash
# The sensitivity of the mean critical speed to each assumed number of the lane tables
# (examples/aero/orwell-lanes.toml, docs/solver.md "Lane tables"): every number moved by −25 % and +25 %
# in turn, the others at their values, on the critical scenarios (Vehicle 1; Lane 4 at β = 110° and
# 120°, Lane 1 at 70° and 90°; U_3s = 28.16 and 34.13 m/s; 30 records, the paper comparison's records).
#
#   scripts/lane-sensitivity.sh [WVBI] [OUT.csv]
#
# WVBI is the wvbi binary (default target/release/wvbi); OUT.csv (default lane-sensitivity.csv) gets one
# row per (number, change, scenario): the mean V_c (km/h), the reference mean and the difference. About
# 13 runs of 240 ladders each, 1–2 minutes each on 2 cores.
set -euo pipefail
cd "$(dirname "$0")/.."
wvbi=$(realpath "${1:-target/release/wvbi}")
out=$(realpath -m "${2:-lane-sensitivity.csv}")
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
cp -r examples "$work/examples"
lanes="$work/examples/aero/orwell-lanes.toml"
cp "$lanes" "$work/lanes.reference.toml"

# The campaign: the paper subset cut to the critical scenarios.
python3 - "$work/examples/paper-subset.toml" "$work/examples/sensitivity.toml" <<'EOF'
import re, sys
s = open(sys.argv[1]).read()
s = re.sub(r'^name = .*$', 'name = "lane-sensitivity"', s, count=1, flags=re.M)
s = re.sub(r'cases = \[.*?\n\]', 'cases = [\n  { lane = 1, beta_deg = [70, 90] },\n  { lane = 4, beta_deg = [110, 120] },\n]', s, count=1, flags=re.S)
s = re.sub(r'^gusts_m_s = .*$', 'gusts_m_s = [28.16, 34.13]', s, count=1, flags=re.M)
open(sys.argv[2], 'w').write(s)
EOF

# mean V_c per scenario of a run: "beta,lane,u3s,mean".
means() {
  "$wvbi" results --db "$1" --stats --csv |
    python3 -c '
import csv, sys
r = csv.DictReader(sys.stdin)
for row in r:
    print("%s,%s,%s,%s" % (row["beta_deg"], row["lane"], row["u3s_m_s"], row["mean_vc_kmh"]))'
}

run() { # name: runs the campaign with the current lanes file into $work/NAME.sqlite
  "$wvbi" run "$work/examples/sensitivity.toml" --db "$work/$1.sqlite" >/dev/null
}

run reference
means "$work/reference.sqlite" > "$work/reference.csv"
echo "number,change,beta_deg,lane,u3s_m_s,mean_vc_kmh,reference_mean_vc_kmh,difference_kmh" > "$out"
for key in regime.onset_deg regime.full_deg windward.side_shielding windward.roll_gain \
           leeward.side_shielding leeward.skew_gain; do
  for change in -0.25 0.25; do
    python3 - "$work/lanes.reference.toml" "$lanes" "$key" "$change" <<'EOF'
import re, sys
src, dst, key, change = sys.argv[1], sys.argv[2], sys.argv[3], float(sys.argv[4])
section, name = key.split('.')
lines = open(src).read().split('\n')
current = None
for i, l in enumerate(lines):
    m = re.match(r'^\[(\w+)\]', l)
    if m:
        current = m.group(1)
    m = re.match(r'^(%s\s*=\s*)([0-9.]+)(.*)$' % name, l)
    if m and current == section:
        v = float(m.group(2)) * (1 + change)
        lines[i] = '%s%r%s' % (m.group(1), v, m.group(3))
open(dst, 'w').write('\n'.join(lines))
EOF
    name="${key//./_}_${change}"
    run "$name"
    means "$work/$name.sqlite" | while IFS=, read -r b l u m; do
      ref=$(grep "^$b,$l,$u," "$work/reference.csv" | cut -d, -f4)
      python3 -c "import sys; m, r = float('$m' or 'nan'), float('$ref' or 'nan'); print('$key,$change,$b,$l,$u,%.2f,%.2f,%+.2f' % (m, r, m - r))" >> "$out"
    done
    echo "$key $change done" >&2
  done
  cp "$work/lanes.reference.toml" "$lanes"
done
echo "wrote $out" >&2
