#!/usr/bin/env bash
# Cortex-M in CI: builds the firmware (firmware-sim/mcu) for thumbv7em-none-eabihf,
# runs the golden cases on it under qemu-system-arm (mps2-an500, Cortex-M7) and compares each
# case's output digest with x86-64's (f32 per network: the two-network f32 file is over the
# board's 16 MiB PSRAM; f16 and int8 with both networks; models/default.sfw on its own
# cases), then checks that `firmware-sim eval --firmware qemu` writes the in-process JSON
# (deterministic, best-of-4 and closed-loop episodes),
# and that episodes under injected link faults (in process and on the board, with a real
# board reset) equal their fault-free runs (about 1.5 min more).
# Run time: 11 min wall after `cargo test --workspace --release`, on a 2-core machine shared
# with other builds (the golden cases on the board 5.1 min of it; the firmware build, the
# conversions and the two 2-episode evals the rest); `.ci/run` prints each step's time.
set -euo pipefail
cd "$(dirname "$0")/.."

sudo=""
[ "$(id -u)" -ne 0 ] && sudo="sudo"
if ! command -v qemu-system-arm >/dev/null || ! command -v jq >/dev/null || ! command -v arm-none-eabi-objdump >/dev/null; then
    $sudo apt-get update -qq
    $sudo apt-get install -y -qq qemu-system-arm jq binutils-arm-none-eabi >/dev/null
fi
# the target's standard library present (however it came) or added now
[ -d "$(rustc --print sysroot)/lib/rustlib/thumbv7em-none-eabihf/lib" ] || rustup target add thumbv7em-none-eabihf
qemu-system-arm --version | head -n1

# from its own directory: its .cargo/config.toml picks the target and the linker script
(cd firmware-sim/mcu && cargo build --release --locked)
# no f64 on the firmware's paths but the object centre (docs/firmware.md, "No f64 on the Cortex-M paths")
bash .ci/f64-calls.sh firmware-sim/mcu/target/thumbv7em-none-eabihf/release/sf-mcu '^structformer_runtime::layers::point_geometry::center$'
cargo build --release --locked -p weights-tool -p firmware-sim
out=target/cortex-m
mkdir -p "$out"

wt=target/release/weights-tool
$wt convert tests/golden/selection --quant f32 -o "$out/golden_selection_f32.sfw"
$wt convert tests/golden/pose --quant f32 -o "$out/golden_pose_f32.sfw"
for q in f16 int8; do
    $wt convert tests/golden/selection tests/golden/pose --quant "$q" -o "$out/golden_$q.sfw"
done

golden=target/release/mcu-golden
for m in golden_selection_f32 golden_pose_f32 golden_f16 golden_int8; do
    $golden --model "$out/$m.sfw" tests/golden/cases/*.safetensors
done
$golden --model models/default.sfw tests/golden/default_cases/*.safetensors

# hardware in the loop: the same episodes, every inference on the emulated board
sim=target/release/firmware-sim
args=(eval --planner model --structure tower --episodes 2 --seed 5)
$sim "${args[@]}" --json "$out/in_process.json"
$sim "${args[@]}" --firmware qemu --json "$out/qemu.json"
# and best-of-B planning (the critic on the board, its Scores reply through the link)
best=(eval --planner model --structure tower --episodes 1 --seed 5 --best-of 4)
$sim "${best[@]}" --json "$out/in_process_best.json"
$sim "${best[@]}" --firmware qemu --json "$out/qemu_best.json"
# and closed-loop placement (a Replan after each placement, answered on the board)
closed=(eval --planner model --structure tower --episodes 1 --seed 5 --closed-loop)
$sim "${closed[@]}" --json "$out/in_process_closed.json"
$sim "${closed[@]}" --firmware qemu --json "$out/qemu_closed.json"
jq -e '[.episodes[].replan_times_s | length] | add > 0' "$out/qemu_closed.json" >/dev/null ||
    { echo "FAIL: the closed-loop episode on the board made no replan" >&2; exit 1; }
# wall times aside, and the link record: on the board its retries depend on wall-clock
# timing (a frame answered after the 250 ms timeout on a loaded machine is sent again)
untimed='walk(if type == "object" then del(.wall_time_s, .mean_wall_time_s, .plan_time_s, .mean_plan_time_s, .replan_times_s, .link) else . end)'
for run in "" _best _closed; do
    if ! cmp <(jq -S "$untimed" "$out/in_process$run.json") <(jq -S "$untimed" "$out/qemu$run.json"); then
        diff <(jq -S "$untimed" "$out/in_process$run.json") <(jq -S "$untimed" "$out/qemu$run.json") | head -n 40
        echo "FAIL: the QEMU firmware's episode JSON differs from the in-process run's${run:+ ($run)}" >&2
        exit 1
    fi
done
# the link under injected faults: every episode equal to the fault-free run (but for times
# and the link record) or ended by a named link error, and faults really injected. In
# process: the two episodes above under every fault kind; on the board: one episode with a
# firmware reset in its request (QEMU's system_reset) and milder rates (each lost frame there
# costs a 250 ms timeout).
faults="flip=1e-3,drop=1e-3,lose=0.01,dup=0.01,trunc=0.01,delay=0.01,reset=0.5"
$sim "${args[@]}" --link-faults "$faults" --fault-seed 1 --json "$out/in_process_faults.json"
qargs=(eval --planner model --structure tower --episodes 1 --seed 5)
$sim "${qargs[@]}" --json "$out/in_process_one.json"
$sim "${qargs[@]}" --firmware qemu --link-faults "flip=2e-4,drop=2e-4,lose=2e-3,dup=2e-3,trunc=2e-3,delay=2e-3,reset=1" --fault-seed 2 --json "$out/qemu_faults.json"
same_or_link_error='def strip: walk(if type == "object" then del(.wall_time_s, .mean_wall_time_s, .plan_time_s, .mean_plan_time_s, .link) else . end);
  [range($a[0].episodes | length) as $i | ($a[0].episodes[$i] | strip) == ($b[0].episodes[$i] | strip) or (($b[0].episodes[$i].failures[0] // "") | startswith("planner: link: "))] | all
  and ([$b[0].episodes[].link.injected[]] | add) > 0'
for pair in "in_process in_process_faults" "in_process_one qemu_faults"; do
    set -- $pair
    if [ "$(jq -n --slurpfile a "$out/$1.json" --slurpfile b "$out/$2.json" "$same_or_link_error")" != true ]; then
        jq -c '.episodes[] | {link, failures}' "$out/$2.json" >&2
        echo "FAIL: $2: an episode under link faults differs from its fault-free run without a link error" >&2
        exit 1
    fi
    jq -c '.episodes[] | {link, failures}' "$out/$2.json"
done
echo "cortex-m: digests equal x86-64's; HIL episode JSON equals the in-process run's (deterministic, best of 4 and closed loop); episodes under link faults equal their fault-free runs"
