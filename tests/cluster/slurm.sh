#!/usr/bin/env bash
# Runs a small sweep on a real single-node SLURM cluster started here, and checks
# that its merged table equals the same sweep run unsharded, value for value.
#
# Starts munged, slurmctld and slurmd by hand (no systemd), each with its own key,
# socket, ports, state and logs in a temporary folder, so nothing of the machine's
# own configuration is used or changed and two copies can run at once. Then:
#   confluent sweep FILE --out D1 --slurm --shards 4; D1/submit.sh; wait;
#   confluent sweep FILE --out D2 --jobs 2; compare D1/table.csv and D2/table.csv;
#   remove one finished run and the summary of another, resubmit two tasks with
#   `sbatch --array=1,3`, check they ran only those two, merge and compare again;
#   resubmit the whole array and the merge job, check nothing ran, compare again;
#   stop a task with SIGTERM, check its run kept a checkpoint and no failed.json,
#   resubmit it and compare with a run never stopped.
# Stops every daemon it started, by PID, on exit; prints the SLURM logs on failure.
# Needs root (it installs slurmctld slurmd slurm-client munge with apt-get if they
# are missing) and python3. KEEP=1 keeps the temporary folder.
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
start_time=$SECONDS

say() { echo "slurm.sh: $*"; }
die() {
  echo "slurm.sh: FAILED: $*" >&2
  exit 1
}

[[ $(id -u) == 0 ]] || die "run as root (it starts SLURM's daemons as root)"
command -v python3 >/dev/null || die "python3 is needed to compare the tables"

missing=()
for c in slurmctld slurmd sbatch munged; do
  command -v "$c" >/dev/null || missing+=("$c")
done
if ((${#missing[@]})); then
  say "installing slurmctld slurmd slurm-client munge (missing: ${missing[*]})"
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
    slurmctld slurmd slurm-client munge >/dev/null
fi

# The binary, built before any daemon starts.
(cd "$root" && cargo build --release -p confluent --quiet)
say "packages and binary ready after $((SECONDS - start_time)) s"
up_time=$SECONDS
target=${CARGO_TARGET_DIR:-target}
[[ $target == /* ]] || target=$root/$target
confluent=$target/release/confluent
[[ -x $confluent ]] || die "no binary at $confluent"

tmp=$(mktemp -d /tmp/confluent-slurm.XXXXXX)
pids=()
ok=0

cleanup() {
  local rc=$?
  set +e
  # Every job of this private cluster is this script's: cancel what is left, and let
  # slurmd end their processes before it stops.
  if ((${#pids[@]} == 3)); then
    scancel --user="$(id -un)" 2>/dev/null
    for _ in $(seq 1 30); do
      [[ -z $(squeue -h -o %A 2>/dev/null) ]] && break
      sleep 0.5
    done
  fi
  if ((!ok)); then
    for f in "$tmp"/munged.log "$tmp"/slurm{ctld,d}.{log,stderr} "$tmp"/slurm\ sweep/slurm-*.out; do
      [[ -s $f ]] || continue
      # A daemon's stderr repeats its log, and matters only when it wrote none.
      [[ $f == *.stderr && -s ${f%.stderr}.log ]] && continue
      echo "----- $f (last 60 lines)" >&2
      tail -n 60 "$f" >&2
    done
    [[ -f $tmp/jobcomp.txt ]] && { echo "----- $tmp/jobcomp.txt" >&2; cat "$tmp/jobcomp.txt" >&2; }
  fi
  # Daemons in reverse order of starting: slurmd, slurmctld, munged.
  local i pid
  for ((i = ${#pids[@]} - 1; i >= 0; i--)); do
    pid=${pids[i]}
    kill "$pid" 2>/dev/null
    for _ in $(seq 1 50); do
      kill -0 "$pid" 2>/dev/null || break
      sleep 0.1
    done
    kill -9 "$pid" 2>/dev/null
    wait "$pid" 2>/dev/null
  done
  if [[ ${KEEP:-0} == 1 ]]; then
    echo "slurm.sh: kept $tmp" >&2
  else
    rm -rf "$tmp"
  fi
  exit "$rc"
}
trap cleanup EXIT
trap 'echo "slurm.sh: interrupted" >&2; exit 130' INT TERM

# Two free ports on 127.0.0.1 for slurmctld and slurmd.
read -r ctld_port slurmd_port < <(python3 -c '
import socket
s = [socket.socket() for _ in range(2)]
for x in s: x.bind(("127.0.0.1", 0))
print(*[x.getsockname()[1] for x in s])')

# munged with its own key and socket.
mkdir -p "$tmp/munge" "$tmp/munge-socket" "$tmp/state" "$tmp/spool"
chmod 700 "$tmp/munge"
chmod 755 "$tmp" "$tmp/munge-socket"
dd if=/dev/urandom of="$tmp/munge/key" bs=1024 count=1 status=none
chmod 400 "$tmp/munge/key"
socket=$tmp/munge-socket/socket
munged -F -f --key-file="$tmp/munge/key" --socket="$socket" --pid-file="$tmp/munge/pid" \
  --seed-file="$tmp/munge/seed" 2>"$tmp/munged.log" &
pids+=($!)
for _ in $(seq 1 50); do
  munge -n -S "$socket" 2>/dev/null | unmunge -S "$socket" >/dev/null 2>&1 && break
  sleep 0.1
done
munge -n -S "$socket" | unmunge -S "$socket" >/dev/null || die "munged did not start"

# The node as slurmd sees it: the machine's real CPUs, topology and memory.
node=$(slurmd -C | head -n 1 | sed -e 's/^NodeName=[^ ]*//')
[[ $node == *CPUs=* ]] || die "slurmd -C gave no CPUs: $node"
export SLURM_CONF=$tmp/slurm.conf
cat >"$SLURM_CONF" <<EOF
ClusterName=confluent-test
SlurmctldHost=localhost(127.0.0.1)
SlurmctldPort=$ctld_port
SlurmdPort=$slurmd_port
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket=$socket
MpiDefault=none
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
SchedulerType=sched/backfill
SchedulerParameters=sched_interval=1
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/filetxt
JobCompLoc=$tmp/jobcomp.txt
StateSaveLocation=$tmp/state
SlurmdSpoolDir=$tmp/spool
SlurmctldPidFile=$tmp/slurmctld.pid
SlurmdPidFile=$tmp/slurmd.pid
SlurmctldLogFile=$tmp/slurmctld.log
SlurmdLogFile=$tmp/slurmd.log
SlurmctldDebug=info
SlurmdDebug=info
ReturnToService=2
MinJobAge=600
NodeName=localhost NodeAddr=127.0.0.1 $node State=UNKNOWN
PartitionName=debug Nodes=localhost Default=YES MaxTime=INFINITE State=UP
EOF

# In the foreground (-D) as background jobs of this shell: their PIDs are known.
slurmctld -D -i >"$tmp/slurmctld.stderr" 2>&1 &
pids+=($!)
slurmd -D -N localhost >"$tmp/slurmd.stderr" 2>&1 &
pids+=($!)
state=
for _ in $(seq 1 60); do
  state=$(sinfo -h -n localhost -o %t 2>/dev/null || true)
  [[ $state == idle ]] && break
  sleep 0.5
done
[[ $state == idle ]] || die "the node is not idle after 30 s (state: ${state:-none})"
say "cluster up in $((SECONDS - up_time)) s: $(sinfo -h -o '%P %D %c %m %t')"

# A sweep of 8 short runs: 2 shape indices x 2 speeds x 2 samples.
cat >"$tmp/sweep.toml" <<'EOF'
[tissue]
cells = 64

[run]
relax_steps = 50
steps = 300
msd_every = 10
fit_from_step = 100
checkpoint_every = 100

[sweep]
"tissue.shape_index" = [3.7, 3.9]
"motility.v0" = [0.05, 0.1]
samples = 2
EOF
# A space in the folder tests the scripts' quoting.
d1="$tmp/slurm sweep"
d2=$tmp/local

# Waits for SLURM jobs to leave the queue, and checks each ended COMPLETED.
wait_jobs() {
  local deadline=$((SECONDS + 300)) left
  while :; do
    left=$(squeue -h -j "$(
      IFS=,
      echo "$*"
    )" -t PD,R,CG,CF,S -o %i 2>/dev/null | wc -l)
    ((left == 0)) && break
    ((SECONDS < deadline)) || die "jobs $* still queued after 300 s"
    sleep 0.5
  done
  local id
  for id in "$@"; do
    # jobcomp/filetxt writes a line per job (per array task) as it ends.
    grep -q "JobId=$id " "$tmp/jobcomp.txt" 2>/dev/null ||
      grep -q "ArrayJobId=$id " "$tmp/jobcomp.txt" 2>/dev/null ||
      die "job $id left no completion record"
  done
  if grep -v "JobState=COMPLETED" "$tmp/jobcomp.txt"; then
    die "a job did not complete"
  fi
}

# Compares two tables value for value except the timing columns, and checks that
# the runs are all there and finished.
compare() {
  python3 - "$1" "$2" "${3:-$d1/sweep.json}" <<'EOF'
import csv, json, sys
timing = {"wall_seconds", "cell_steps_per_second"}
a, b = (list(csv.DictReader(open(p, newline=""))) for p in sys.argv[1:3])
runs = len(json.load(open(sys.argv[3]))["runs"])
errors = []
if len(a) != runs or len(b) != runs:
    errors.append(f"rows: {len(a)} and {len(b)}, the sweep has {runs} runs")
if a and b and list(a[0]) != list(b[0]):
    errors.append(f"columns differ:\n  {list(a[0])}\n  {list(b[0])}")
for x, y in zip(a, b):
    for t, r in (("first", x), ("second", y)):
        if r["status"] != "finished":
            errors.append(f"{t} table: {r['folder']} is {r['status']}")
    for k in x:
        if k not in timing and x[k] != y.get(k):
            errors.append(f"{x['folder']}: {k} = {x[k]} and {y.get(k)}")
    if not x["D"]:
        errors.append(f"{x['folder']}: no D")
if errors:
    sys.exit("tables differ:\n" + "\n".join(errors))
print(f"  {runs} runs, {len(a[0])} columns: equal but for {sorted(timing)}")
EOF
}

# 1. The sweep as a SLURM job array of 4 shards, then the merge.
"$confluent" sweep "$tmp/sweep.toml" --out "$d1" --slurm --shards 4 --time-per-shard 10
for f in sweep.sbatch merge.sbatch submit.sh sweep.toml sweep.json; do
  [[ -s $d1/$f ]] || die "--slurm did not write $f"
done
line=$("$d1/submit.sh" --partition=debug)
say "$line"
[[ $line =~ ^submitted\ array\ ([0-9]+)\ and\ merge\ ([0-9]+)$ ]] || die "submit.sh said: $line"
array=${BASH_REMATCH[1]}
merge=${BASH_REMATCH[2]}
wait_jobs "$array" "$merge"
n=$(grep -c "JobState=COMPLETED" "$tmp/jobcomp.txt")
((n == 5)) || die "expected 5 completed jobs (4 tasks and the merge), found $n"
[[ -s $d1/table.csv ]] || die "the merge job wrote no table.csv"
say "array $array (4 tasks) and merge $merge completed, $((SECONDS - up_time)) s after the start of the cluster"

# 2. The same sweep unsharded on this machine.
"$confluent" sweep "$tmp/sweep.toml" --out "$d2" --jobs 2 --quiet
say "comparing the SLURM table with the unsharded one"
compare "$d1/table.csv" "$d2/table.csv"

# 3. Resubmission: a lost run of shard 1 runs again, a run of shard 3 whose summary
# is gone resumes from its checkpoint, and nothing else is redone.
lost=$("$confluent" sweep "$tmp/sweep.toml" --out "$d1" --shard 1/4 --dry-run | awk '!/^#/ {print $1; exit}')
cut=$("$confluent" sweep "$tmp/sweep.toml" --out "$d1" --shard 3/4 --dry-run | awk '!/^#/ {print $1; exit}')
[[ -n $lost && -n $cut ]] || die "no runs in shards 1 and 3"
rm -r "${d1:?}/$lost"
rm "$d1/$cut/summary.json"
rm "$d1/table.csv"
out=$(sbatch --parsable --wait --array=1,3 "$d1/sweep.sbatch") || die "resubmitted tasks failed"
resub=${out%%;*}
wait_jobs "$resub"
grep -q "2 runs: 1 ran, 0 resumed, 1 already finished, 0 failed" "$d1/slurm-${resub}_1.out" ||
  die "task 1 did not rerun just its lost run: $(cat "$d1/slurm-${resub}_1.out")"
grep -q "2 runs: 0 ran, 1 resumed, 1 already finished, 0 failed" "$d1/slurm-${resub}_3.out" ||
  die "task 3 did not just resume its cut run: $(cat "$d1/slurm-${resub}_3.out")"
"$confluent" merge "$d1" --out "$d1/table.csv"
say "comparing the table after resubmitting tasks 1 and 3 with the unsharded one"
compare "$d1/table.csv" "$d2/table.csv"

# 4. The whole array again, then the merge job alone: every task skips its runs.
out=$(sbatch --parsable --wait "$d1/sweep.sbatch") || die "the resubmitted array failed"
again=${out%%;*}
wait_jobs "$again"
for k in 0 1 2 3; do
  grep -q "2 runs: 0 ran, 0 resumed, 2 already finished, 0 failed" "$d1/slurm-${again}_$k.out" ||
    die "task $k of the resubmitted array ran something: $(cat "$d1/slurm-${again}_$k.out")"
done
rm "$d1/table.csv"
out=$(sbatch --parsable --wait "$d1/merge.sbatch") || die "the merge job failed"
wait_jobs "${out%%;*}"
say "comparing the table of the resubmitted array's merge job with the unsharded one"
compare "$d1/table.csv" "$d2/table.csv"
n=$(grep -c "JobState=COMPLETED" "$tmp/jobcomp.txt")
((n == 12)) || die "expected 12 completed jobs in all, found $n"

# 5. A task stopped by SIGTERM (what SLURM sends at a time limit, here from
# scancel) checkpoints its run and writes no failed.json; resubmitted, it resumes
# the run to the table of a run never stopped. Last: its job is not COMPLETED.
cat >"$tmp/long.toml" <<'EOF'
[tissue]
cells = 256

[run]
relax_steps = 500
steps = 200000
checkpoint_every = 2000

[sweep]
"tissue.shape_index" = [3.8]
EOF
d3=$tmp/stopped
run=$d3/shape_index=3.8
"$confluent" sweep "$tmp/long.toml" --out "$d3" --slurm --shards 1 --time-per-shard 10 >/dev/null
out=$(sbatch --parsable --partition=debug "$d3/sweep.sbatch")
stopped=${out%%;*}
for _ in $(seq 1 1200); do
  [[ -f $run/checkpoint.json ]] && break
  sleep 0.1
done
[[ -f $run/checkpoint.json ]] || die "job $stopped wrote no checkpoint in 120 s"
scancel --signal=TERM --full "$stopped"
for _ in $(seq 1 600); do
  [[ -z $(squeue -h -j "$stopped" -o %i 2>/dev/null) ]] && break
  sleep 0.1
done
[[ -z $(squeue -h -j "$stopped" -o %i 2>/dev/null) ]] || die "job $stopped still queued 60 s after SIGTERM"
grep -q "interrupted by SIGTERM" "$d3/slurm-${stopped}_0.out" ||
  die "job $stopped did not report the signal: $(cat "$d3/slurm-${stopped}_0.out")"
[[ ! -e $run/failed.json ]] || die "a stopped run wrote failed.json: $(cat "$run/failed.json")"
[[ ! -e $run/summary.json ]] || die "job $stopped finished its run before the signal"
grep -q "^interrupt shape_index=3.8" "$d3/sweep.log" || die "sweep.log: $(cat "$d3/sweep.log")"
at=$(python3 -c 'import json, sys; print(json.load(open(sys.argv[1]))["state"]["step"])' "$run/checkpoint.json")
say "job $stopped stopped by SIGTERM with its run checkpointed at step $at"
out=$(sbatch --parsable --wait "$d3/sweep.sbatch") || die "the resubmitted stopped task failed"
resumed=${out%%;*}
grep -q "1 runs: 0 ran, 1 resumed, 0 already finished, 0 failed" "$d3/slurm-${resumed}_0.out" ||
  die "the resubmitted task did not resume its run: $(cat "$d3/slurm-${resumed}_0.out")"
"$confluent" sweep "$tmp/long.toml" --out "$tmp/long-local" --jobs 1 --quiet >/dev/null
"$confluent" merge "$d3" --out "$d3/table.csv" >/dev/null
say "comparing the resumed run's table with that of a run never stopped"
compare "$d3/table.csv" "$tmp/long-local/table.csv" "$d3/sweep.json"

ok=1
say "passed in $((SECONDS - start_time)) s ($((SECONDS - up_time)) s from the start of the cluster)"
