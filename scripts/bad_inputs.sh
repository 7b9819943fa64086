#!/usr/bin/env bash
# Careless and hostile inputs through the real programs (the demo,
# run_scenario, plantnav_node), each under a timeout and an 8 GB address
# space limit; prints a Markdown table of what each got (docs/RELIABILITY.md
# holds its latest output). A row fails when the program panicked, crashed,
# hung or exited 0 on an input it should have refused.
#
#   scripts/bad_inputs.sh > /tmp/bad_inputs.md
set -uo pipefail
cd "$(dirname "$0")/.."
root=$PWD
# The binaries `cargo xtask test` builds (every row is about an error
# path; building one package alone would resolve features differently and
# rebuild half the tree).
target="${CARGO_TARGET_DIR:-target}/debug"
for b in examples/demo examples/run_scenario plantnav_node; do
    [ -x "$target/$b" ] || { echo "$target/$b is missing: run cargo xtask test first" >&2; exit 1; }
done
demo="$target/examples/demo"
run_scenario="$target/examples/run_scenario"
node="$target/plantnav_node"
export ORT_DYLIB_PATH="${ORT_DYLIB_PATH:-$root/target/onnxruntime/libonnxruntime.so.1.31.1}"
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
failures=0

# A scenario or world with `sed` edits; worlds are copied next to it.
scenario() { # name source-scenario sed-expression-for-scenario [sed-expression-for-world]
    local dir="$work/$1"
    mkdir -p "$dir"
    local world
    world=$(sed -n 's/^world = "\(.*\)"/\1/p' "$2")
    sed "${4:-s/^//}" "sim_scenarios/$world" > "$dir/world.toml"
    sed -e 's|^world = .*|world = "world.toml"|' -e "$3" "$2" > "$dir/s.toml"
    echo "$dir/s.toml"
}

# One row: description, then the command; the first line of stderr that
# names a problem is shown.
row() {
    local what=$1
    shift
    local out rc verdict
    out=$(timeout 120 prlimit --as=8000000000 -- "$@" 2>&1 >/dev/null)
    rc=$?
    local message
    message=$(echo "$out" | grep -v '^\s*$' | grep -iE 'error|invalid|must|not |cannot|refus|no such|larger|folder|looks at nothing|expected|at most|panick' | head -1 | cut -c1-220)
    if [ $rc -eq 124 ]; then verdict="HANG"; failures=$((failures + 1))
    elif echo "$out" | grep -q "panicked"; then verdict="PANIC"; failures=$((failures + 1))
    elif [ $rc -ge 128 ]; then verdict="CRASH ($rc)"; failures=$((failures + 1))
    elif [ $rc -eq 0 ]; then verdict="ACCEPTED"; failures=$((failures + 1))
    else verdict="error ($rc)"
    fi
    message=${message//|/\\|}
    echo "| $what | $verdict | \`${message:-(no message)}\` |"
}

echo "| input | outcome | message |"
echo "|---|---|---|"
oa=sim_scenarios/open_aisle.toml
demo_s=sim_scenarios/row_end_touch.toml
row "box \`at = [nan, 0.0]\`" "$run_scenario" "$(scenario box_nan $oa '' '0,/^at = \[/s/^at = \[[^,]*,/at = [nan,/')"
row "box \`at = [1e12, 0.0]\`" "$run_scenario" "$(scenario box_far $oa '' '0,/^at = \[/s/^at = \[[^,]*,/at = [1e12,/')"
row "row of length 1e-320 (found by fuzzing)" "$run_scenario" "$(scenario row_len $oa '' '0,/^from = /s/^from = .*/from = [0.0, -1.6]/; 0,/^to = /s/^to = .*/to = [1e-320, -1.6]/')"
row "row \`height = 0.1\`" "$run_scenario" "$(scenario short_row $oa '' '0,/^to = /s/^to = \(.*\)/to = \1\nheight = 0.1/')"
row "row \`end_overgrowth = 1e6\`" "$run_scenario" "$(scenario overgrowth $oa '' '0,/^to = /s/^to = \(.*\)/to = \1\nend_overgrowth = 1e6/')"
row "\`robot.start = [nan, …]\`" "$run_scenario" "$(scenario start_nan $oa 's/^start = \[[^,]*,/start = [nan,/')"
row "\`robot.body.camera_position = [nan, 0, 0.6]\`" "$run_scenario" "$(scenario cam_nan $oa 's/^\[robot\]/[robot]\nbody = { camera_position = [nan, 0.0, 0.6] }/')"
row "\`robot.body.camera_pitch_deg = -80\`" "$run_scenario" "$(scenario pitch $oa 's/^\[robot\]/[robot]\nbody = { camera_pitch_deg = -80.0 }/')"
row "\`robot.body.max_speed = 1e9\`" "$run_scenario" "$(scenario speed $oa 's/^\[robot\]/[robot]\nbody = { max_speed = 1e9 }/')"
row "\`time_limit = 1e12\`" "$run_scenario" "$(scenario time $oa 's/^time_limit = .*/time_limit = 1e12/')"
row "\`robot.goal_tolerance = 1e9\`" "$run_scenario" "$(scenario tol $oa 's/^\[robot\]/[robot]\ngoal_tolerance = 1e9/')"
row "camera 40000×40000" "$run_scenario" "$(scenario cam_big $oa '$a [camera]\nwidth = 40000\nheight = 40000')"
row "\`noise.max_depth = 0.01\`" "$run_scenario" "$(scenario depth $oa '$a [noise]\nmax_depth = 0.01')"
row "\`noise.registration_offset = [100000, 0]\`" "$run_scenario" "$(scenario reg $oa '$a [noise]\nregistration_offset = [100000, 0]')"
row "\`lighting.sun = nan\`" "$run_scenario" "$(scenario sun $oa '$a [lighting]\nsun = nan')"
row "\`costmap.inflation_radius = nan\`" "$run_scenario" "$(scenario infl_nan $oa 's/^\[costmap\]/[costmap]\ninflation_radius = nan/')"
row "\`costmap.inflation_radius = -5\`" "$run_scenario" "$(scenario infl_neg $oa 's/^\[costmap\]/[costmap]\ninflation_radius = -5.0/')"
row "\`costmap.origin = [nan, …]\`" "$run_scenario" "$(scenario origin $oa 's/^origin = \[[^,]*,/origin = [nan,/')"
row "\`costmap.resolution = 1e-9\`" "$run_scenario" "$(scenario res $oa 's/^\[costmap\]/[costmap]\nresolution = 1e-9/')"
s=$(scenario dir_world $oa 's|^world = .*|world = "."|')
row "world path is a folder" "$run_scenario" "$s"
s=$(scenario zero_world $oa 's|^world = .*|world = "/dev/zero"|')
row "world path is \`/dev/zero\`" "$run_scenario" "$s"
python3 -c "print('a = ' + '[' * 100000)" > "$work/deep.toml"
row "a TOML 100 000 brackets deep" "$run_scenario" "$work/deep.toml"
touch "$work/a_file"
row "\`--out\` names a file" "$run_scenario" "$oa" --out "$work/a_file"
row "\`--out\` under /proc" "$run_scenario" "$oa" --out /proc/plantnav_out
row "a network scenario given to run_scenario" "$run_scenario" "$demo_s"
row "person \`start = [1e308, …]\` (found by fuzzing)" "$demo" "$(scenario person_far $demo_s 's/^start = \[5.7, -0.85\]/start = [1e308, -0.85]/')"
row "person \`dwell = 1e12\`" "$demo" "$(scenario dwell $demo_s 's/^touch_named = 5/touch_named = 5\ndwell = 1e12/')"
row "person \`dwell = nan\`" "$demo" "$(scenario dwell_nan $demo_s 's/^touch_named = 5/touch_named = 5\ndwell = nan/')"
row "\`model.refine.keyframes = 1000000000\`" "$demo" "$(scenario kf $demo_s 's/^keyframes = 10/keyframes = 1000000000/')"
row "demo \`--threads 100000\`" "$demo" --threads 100000
python3 - "$work/rows.head.json" <<'EOF'
import json, sys
head = json.load(open("models/plantnav_scene.head.json"))
head["rows"] = head["rows"] * (1_000_000 // len(head["rows"]))
json.dump(head, open(sys.argv[1], "w"))
EOF
row "a head of 10⁶ rows" "$demo" --head "$work/rows.head.json"
node_config() { # name sed-expression
    local f="$work/$1.node.toml"
    sed -e "s|\.\./models/|$root/models/|" -e "$2" config/plantnav_node.toml > "$f"
    echo "$f"
}
row "node \`name = \"plant-nav\"\`" "$node" --config "$(node_config name 's/^name = .*/name = "plant-nav"/')"
row "node \`namespace = \"robot\"\`" "$node" --config "$(node_config ns 's/^namespace = .*/namespace = "robot"/')"
row "node \`topics.goal = \"/goal pose\"\`" "$node" --config "$(node_config topic 's|^goal = .*|goal = "/goal pose"|')"
row "node \`model.threads = 100000\`" "$node" --config "$(node_config threads 's/^threads = 2/threads = 100000/')"
row "node TF \`tolerance_s = nan\`" "$node" --config "$(node_config tf 's/^source = "pose_stamped"/source = "tf"\ntolerance_s = nan/')"
row "node \`sync.tolerance_s = nan\`" "$node" --config "$(node_config sync 's/^tolerance_s = 0.02.*/tolerance_s = nan/')"
row "node \`navigator.costmap.resolution = 1e-9\`" "$node" --config "$(node_config res 's/^resolution = 0.05.*/resolution = 1e-9/')"
row "node config is \`/dev/zero\`" "$node" --config /dev/zero
echo
echo "failures: $failures"
[ "$failures" -eq 0 ]
