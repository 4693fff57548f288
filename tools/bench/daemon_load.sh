#!/usr/bin/env bash
# Load test of the real daemon from outside: `inflink serve` replaying a recording in real time
# (115 fps for the bundled stereo recordings), CLIENTS watching clients as separate processes
# (`inflink query watch`), then the daemon's own ?STATS; (end-to-end latency percentiles: frame
# arrival to the state written to each client's socket; drops), its peak resident memory, and
# how many states each client received, and the steal time during the run (CPU time the
# hypervisor gave other guests: on a shared virtual machine the p99 misses come with it).
#
# Usage: [INFLINK=BINARY] [WAIT=park|spin] [PARALLEL_EYES=true|false] [RT=PRIORITY] tools/bench/daemon_load.sh [CLIENTS=16] [SECONDS=20] [RECORDING=recordings/stereo-multi.mcap]
# INFLINK runs that binary (both daemon and clients) instead of building target/release/inflink,
# to alternate two builds. WAIT sets the daemon's pipeline.wait (default park), PARALLEL_EYES its pipeline.parallel_eyes
# (default false). RT runs the daemon under SCHED_FIFO at
# that priority (`chrt -f`, which needs root or CAP_SYS_NICE), as the service unit's
# CPUSchedulingPolicy=fifo would; the clients stay at normal priority.
set -euo pipefail
cd "$(dirname "$0")/../.."
clients=${1:-16}
seconds=${2:-20}
rec=${3:-recordings/stereo-multi.mcap}
wait_mode=${WAIT:-park}
parallel_eyes=${PARALLEL_EYES:-false}
rt=()
if [[ -n ${RT:-} ]]; then rt=(chrt -f "$RT"); fi
if [[ -n ${INFLINK:-} ]]; then
  bin=$INFLINK
else
  bin=target/release/inflink
  cargo build --release --quiet
fi
dir=$(mktemp -d)
trap 'kill $(jobs -p) 2>/dev/null || true; rm -rf "$dir"' EXIT
sock=$dir/inflink.sock
cat >"$dir/inflink.toml" <<TOML
[source]
spec = "replay:$rec"
realtime = true
loop = true
[socket]
path = "$sock"
[pipeline]
wait = "$wait_mode"
parallel_eyes = $parallel_eyes
TOML
"${rt[@]}" "$bin" serve --config "$dir/inflink.toml" 2>"$dir/serve.log" &
daemon=$!
for _ in $(seq 100); do [[ -S $sock ]] && break; sleep 0.1; done
for i in $(seq "$clients"); do
  "$bin" query --socket "$sock" --timeout 0 watch >"$dir/client$i.jsonl" &
done
steal() { awk '$1 == "cpu" { print $9 }' /proc/stat; }
steal0=$(steal)
sleep "$seconds"
steal1=$(steal)
"$bin" query --socket "$sock" stats --pretty
grep VmHWM "/proc/$daemon/status"
# /proc/stat counts in USER_HZ, 100 a second.
echo "steal: $(( (steal1 - steal0) * 10 )) ms of the CPUs' time during the ${seconds} s"
kill -TERM "$daemon"
wait "$daemon"
for i in $(seq "$clients"); do
  echo "client $i: $(grep -c '"class":"STATE"' "$dir/client$i.jsonl") states"
done
