#!/usr/bin/env bash
# Integration test of tools/slurm/ on a real one-node Slurm cluster (Debian slurm-wlm + munge, both
# installed by tools/bootstrap; this script installs nothing):
#   1. starts munged (a key generated here), slurmctld and slurmd on this host over loopback, from
#      a slurm.conf in a temporary folder (no cgroups, no accounting, no system files touched), and
#      stops them on exit, whatever happens;
#   2. builds the small sample world with one plain `giftprep make` (workspace A, the reference),
#      builds it again through tools/slurm/submit as a 4-task array + final job (workspace B), and
#      compares the digests of every file under out/; B's status must show nothing stale and every
#      episode must have been built by exactly one array task;
#   3. in workspace C, kills one array task with SIGKILL mid-run, checks that nothing is corrupt
#      (status works, out/ holds only complete files equal to A's, the killed shard is not all
#      fresh, the others are), resubmits that index alone, and compares the digests with A again;
#   4. in workspace D, scancels one array task mid-run while the final job waits (afterany): the
#      final job's plain make finishes that task's episodes; the digests equal A's again.
# Any mismatch, or daemons that do not come up, fails the test (exit 1) with the reason and the
# daemons' logs; it never skips. About 1-2 minutes on two cores.
#
#   tools/slurm/test_cluster.sh BINARY_DIR     # the folder with giftprep and giftprep-samples
#
# Needs root (slurmd launches the jobs). GIFTPREP_TEST_KEEP=1 keeps the temporary folder (daemon
# logs, workspaces); GIFTPREP_TEST_LIMIT_S (default 420) is the script's own time limit.
set -euo pipefail
export LC_ALL=C  # one sort order for sort, comm and diff

t_start=$SECONDS
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
fail() {
  echo "test_cluster: FAIL: $*" >&2
  exit 1
}
log() { echo "test_cluster: [$((SECONDS - t_start))s] $*"; }

[ $# -eq 1 ] || fail "usage: $0 BINARY_DIR"
bin="$(cd "$1" && pwd)" || fail "$1: no such folder"
giftprep="$bin/giftprep"
samples="$bin/giftprep-samples"
[ -x "$giftprep" ] || fail "$giftprep: not built"
[ -x "$samples" ] || fail "$samples: not built"
for c in slurmctld slurmd sbatch squeue scontrol sinfo scancel munged munge; do
  command -v "$c" >/dev/null ||
    fail "$c not found: the Debian packages slurm-wlm and munge are missing (tools/bootstrap installs them)"
done
[ "$(id -u)" -eq 0 ] || fail "slurmd must run as root to launch jobs (this test runs it from a temp folder; run as root)"

# A test run inside a Slurm job (CI on a cluster) must not leak that job's settings into ours.
while IFS='=' read -r name _; do
  case "$name" in SLURM_* | SBATCH_* | SALLOC_* | SQUEUE_* | SINFO_* | SCONTROL_*) unset "$name" ;; esac
done < <(env)

tmp="$(mktemp -d "${TMPDIR:-/tmp}/giftprep-slurm.XXXXXX")"
chmod 0755 "$tmp"  # munged wants its socket folder searchable by all
conf="$tmp/etc/slurm.conf"
export SLURM_CONF="$conf"
daemons_started=0
watchdog=""

dump_logs() {
  for f in "$tmp"/log/*.log; do
    [ -f "$f" ] || continue
    echo "---- $f (last 25 lines)" >&2
    tail -n 25 "$f" >&2
  done
}

stop_pidfile() {  # stop_pidfile FILE NAME: TERM, then KILL after 10 s; only the pid we started
  local f="$1" pid
  [ -s "$f" ] || return 0
  pid="$(cat "$f")"
  kill -0 "$pid" 2>/dev/null || return 0
  kill -TERM "$pid" 2>/dev/null || true
  for _ in $(seq 100); do
    kill -0 "$pid" 2>/dev/null || return 0
    sleep 0.1
  done
  echo "test_cluster: $2 (pid $pid) ignored SIGTERM; killing it" >&2
  kill -KILL "$pid" 2>/dev/null || true
}

cleanup() {
  local rc=$?
  set +e
  [ -z "$watchdog" ] || kill "$watchdog" 2>/dev/null
  if [ "$daemons_started" = 1 ]; then
    [ $rc -eq 0 ] || dump_logs
    # Jobs first (slurmstepd outlives slurmd otherwise), then the daemons.
    local jobs=()
    mapfile -t jobs < <(timeout 10 squeue -h -o %A 2>/dev/null | sort -u)
    [ ${#jobs[@]} -eq 0 ] || timeout 10 scancel --full "${jobs[@]}" >/dev/null 2>&1
    for _ in $(seq 100); do
      [ -z "$(timeout 5 squeue -h -o %A 2>/dev/null)" ] && break
      sleep 0.1
    done
    timeout 10 scontrol shutdown >/dev/null 2>&1
  fi
  stop_pidfile "$tmp/run/slurmd.pid" slurmd
  stop_pidfile "$tmp/run/slurmctld.pid" slurmctld
  stop_pidfile "$tmp/run/munged.pid" munged
  if [ "${GIFTPREP_TEST_KEEP:-0}" = 1 ]; then
    echo "test_cluster: kept $tmp" >&2
  else
    rm -rf "$tmp"
  fi
  [ $rc -eq 0 ] && log "PASS ($((SECONDS - t_start)) s)"
  exit $rc
}
trap cleanup EXIT
trap 'echo "test_cluster: FAIL: interrupted" >&2; exit 130' INT TERM
# Our own time limit, below CTest's TIMEOUT: CTest kills with SIGKILL, which would leave the
# daemons running; a SIGTERM from here still runs cleanup.
limit_s="${GIFTPREP_TEST_LIMIT_S:-420}"
(
  trap 'kill "$s" 2>/dev/null; exit 0' TERM
  sleep "$limit_s" &
  s=$!
  wait "$s" && echo "test_cluster: FAIL: over $limit_s s" >&2 && kill -TERM $$
) &
watchdog=$!

# ---------------------------------------------------------------------------------------------
# The cluster.

port_free() { ! (exec 3<>"/dev/tcp/127.0.0.1/$1") 2>/dev/null; }
ctld_port=""
for _ in $(seq 50); do
  p=$((20000 + RANDOM % 20000))
  if port_free "$p" && port_free $((p + 1)); then
    ctld_port=$p
    break
  fi
done
[ -n "$ctld_port" ] || fail "no two free TCP ports on 127.0.0.1"

node="$(hostname -s)"
cpus="$(nproc)"
mkdir -p "$tmp"/{etc,run,log,spool,state,munge}
chmod 0700 "$tmp/munge"
head -c 1024 /dev/urandom >"$tmp/munge/munge.key"
chmod 0400 "$tmp/munge/munge.key"
socket="$tmp/run/munge.socket"

cat >"$conf" <<EOF
# One-node test cluster of tools/slurm/test_cluster.sh: this host over loopback.
ClusterName=giftpreptest
SlurmctldHost=$node(127.0.0.1)
SlurmctldPort=$ctld_port
SlurmdPort=$((ctld_port + 1))
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
AuthInfo=socket=$socket
CredType=cred/munge
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
SchedulerType=sched/builtin
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
MpiDefault=none
MailProg=/bin/true
ReturnToService=2
KillWait=5
MinJobAge=600
SlurmdSpoolDir=$tmp/spool
StateSaveLocation=$tmp/state
SlurmctldPidFile=$tmp/run/slurmctld.pid
SlurmdPidFile=$tmp/run/slurmd.pid
SlurmctldLogFile=$tmp/log/slurmctld.log
SlurmdLogFile=$tmp/log/slurmd.log
SlurmctldDebug=info
SlurmdDebug=info
NodeName=$node NodeAddr=127.0.0.1 NodeHostname=$node CPUs=$cpus RealMemory=200 State=UNKNOWN
PartitionName=test Nodes=$node Default=YES MaxTime=INFINITE State=UP
EOF

log "starting munged, slurmctld and slurmd ($node, 127.0.0.1:$ctld_port, $cpus CPUs) in $tmp"
munged --key-file="$tmp/munge/munge.key" --socket="$socket" --pid-file="$tmp/run/munged.pid" \
  --log-file="$tmp/log/munged.log" --seed-file="$tmp/munge/munged.seed" ||
  { dump_logs; fail "munged did not start (log above)"; }
munge -S "$socket" -n | unmunge -S "$socket" >/dev/null ||
  { dump_logs; fail "munge cannot encode/decode a credential through $socket"; }
daemons_started=1
slurmctld -i || fail "slurmctld did not start (log above)"
slurmd -N "$node" || fail "slurmd did not start (log above)"
state=""
for _ in $(seq 300); do
  state="$(sinfo -h -N -n "$node" -o %T 2>/dev/null || true)"
  [ "$state" = idle ] && break
  sleep 0.1
done
[ "$state" = idle ] || fail "node $node is '${state:-unreachable}', not idle, 30 s after start (logs above)"
log "cluster up: node $node idle"


# ---------------------------------------------------------------------------------------------
# Helpers.

# wait_jobs LIMIT_S ID...: until none of the jobs (array tasks included) is pending or running.
wait_jobs() {
  local limit=$1 active
  shift
  local ids deadline=$((SECONDS + limit))
  ids="$(IFS=,; echo "$*")"
  while :; do
    active="$(squeue -h -j "$ids" -o '%i %T' 2>/dev/null || true)"
    [ -z "$active" ] && return 0
    [ $SECONDS -lt $deadline ] || fail "jobs $ids still active after $limit s: $active"
    sleep 0.5
  done
}

# job_states ID: "JobId=.. ArrayTaskId=.. JobState=.. ExitCode=.." per job or array task (the
# records stay MinJobAge = 600 s after the end).
job_states() {
  scontrol -o show job "$1" | awk '{
    for (i = 1; i <= NF; i++) if ($i ~ /^(JobId|ArrayTaskId|JobState|ExitCode)=/) printf "%s ", $i
    print ""
  }'
}

show_job_logs() {
  local f
  for f in "$1"/.giftprep/slurm/*.out; do
    [ -f "$f" ] || continue
    echo "---- $f" >&2
    cat "$f" >&2
  done
}

expect_completed() {  # expect_completed WHAT ID WS: every task COMPLETED with exit 0:0
  local bad
  bad="$(job_states "$2" | grep -v 'JobState=COMPLETED ExitCode=0:0' || true)"
  [ -z "$bad" ] || { show_job_logs "$3"; fail "$1 (job $2) did not complete cleanly: $bad"; }
}

digests() { (cd "$1/out" && find . -type f -print0 | sort -z | xargs -0 -r sha256sum); }

compare_out() {  # compare_out WS: the same files under out/ as A, with the same bytes
  if ! diff <(digests "$tmp/A") <(digests "$1") >"$tmp/diff.txt"; then
    cat "$tmp/diff.txt" >&2
    fail "out/ of $(basename "$1") differs from the single-process reference A (< A, > $(basename "$1"))"
  fi
}

expect_nothing_stale() {  # every item of `status --json` fresh
  local bad
  bad="$("$giftprep" -w "$1" status --json | grep -v '"state":"fresh"' || true)"
  [ -z "$bad" ] || { "$giftprep" -w "$1" status --explain >&2; fail "$(basename "$1"): not all fresh: $bad"; }
  "$giftprep" -w "$1" status | sed 's/^/    /'
}

# built_items WS GLOB: "stage episode" per per-episode item that the run logs .giftprep/runs/GLOB
# say was built ("decision": "run"), sorted.
built_items() {
  python3 -c '
import glob, json, os, sys
for path in glob.glob(os.path.join(sys.argv[1], sys.argv[2])):
    for line in open(path):
        e = json.loads(line)
        if e.get("decision") == "run" and "episode" in e:
            print(e["stage"], e["episode"])
' "$1/.giftprep/runs" "$2" | sort
}

# shard_episodes WS I/N: the episode ids of that shard, one a line.
shard_episodes() {
  "$giftprep" -w "$1" status --json --shard "$2" replay | sed -nE 's/.*"episode":"([^"]+)".*/\1/p'
}

# staging_leftovers WS: what is in .giftprep/staging/ besides the (empty) records/ folder.
staging_leftovers() {
  (cd "$1/.giftprep/staging" 2>/dev/null && find . -mindepth 1 ! -path ./records | sed 's|^\./||')
}

# pick_shard WS: kill_k = the shard of 4 with the most episodes, kill_eps = its episode ids.
pick_shard() {
  local k n best=0
  kill_k=0
  for k in 0 1 2 3; do
    n=$(shard_episodes "$1" "$k/4" | wc -l)
    if [ "$n" -gt "$best" ]; then best=$n; kill_k=$k; fi
  done
  mapfile -t kill_eps < <(shard_episodes "$1" "$kill_k/4")
}

# wait_mid_run WS K EPISODE...: until array task K runs and has committed its first item (a
# manifest record of one of its episodes); sets pid and holder. A running task names itself in its
# shard lock (pipeline/lock.cc): "giftprep pid N (make --shard K/4, started ...)".
wait_mid_run() {
  local ws="$1" k="$2" e found deadline=$((SECONDS + 120))
  shift 2
  local lockfile="$ws/.giftprep/lock.shard-$k-4"
  pid=""
  while [ -z "$pid" ]; do
    [ $SECONDS -lt $deadline ] || { show_job_logs "$ws"; fail "$(basename "$ws"): task $k committed nothing in 120 s"; }
    sleep 0.05
    holder="$(cat "$lockfile" 2>/dev/null || true)"
    [[ "$holder" =~ pid\ ([0-9]+) ]] || continue
    found=""
    for e in "$@"; do [ -f "$ws/.giftprep/manifest/$e.json" ] && found=1; done
    [ -n "$found" ] && pid="${BASH_REMATCH[1]}"
  done
  # Ours only, and still running: the giftprep of task K on this workspace.
  tr '\0' ' ' <"/proc/$pid/cmdline" 2>/dev/null | grep -qF -- "$ws make --shard $k/4" ||
    fail "$(basename "$ws"): pid $pid (from $lockfile) is not task $k's giftprep any more: it finished before the kill"
}

new_workspace() {  # new_workspace NAME: A's giftprep.yaml, its sources through a symlink
  mkdir -p "$tmp/$1"
  cp "$tmp/A/giftprep.yaml" "$tmp/$1/giftprep.yaml"
  ln -s "$tmp/A/libero" "$tmp/$1/libero"
}

# ---------------------------------------------------------------------------------------------
# The sample world and the single-process reference, A.

log "generating the sample world"
"$samples" "$tmp/A" --tasks pick_place,bimanual_insert --demos 2 --no-rgbd >"$tmp/log/samples.txt" 2>&1 ||
  { cat "$tmp/log/samples.txt" >&2; fail "giftprep-samples failed"; }
printf '%s\n' 'version: 1' 'sources:' '  - {name: libero, kind: sim_hdf5, path: libero}' \
  'replay: {cameras: [agentview, robot0_eye_in_hand]}' 'affordance: {slots: 5}' >"$tmp/A/giftprep.yaml"

log "A: plain giftprep make (the reference)"
"$giftprep" -w "$tmp/A" make -k --progress plain >"$tmp/log/A.txt" 2>&1 ||
  { cat "$tmp/log/A.txt" >&2; fail "the single-process make in A failed"; }
grep '^make:' "$tmp/log/A.txt" | sed 's/^/    /'
n_files=$(digests "$tmp/A" | wc -l)
mapfile -t episodes < <(shard_episodes "$tmp/A" 0/1)
[ "$n_files" -gt 0 ] && [ "${#episodes[@]}" -gt 0 ] || fail "A built nothing"
log "A: ${#episodes[@]} episodes, $n_files files under out/"
for k in 0 1 2 3; do
  echo "    shard $k/4: $(shard_episodes "$tmp/A" "$k/4" | tr '\n' ' ')"
done

# ---------------------------------------------------------------------------------------------
# B: a 4-task array and the final job through tools/slurm/submit.

new_workspace B
log "B: tools/slurm/submit -n 4 -c 1 B"
"$here/submit" -n 4 -c 1 --giftprep "$giftprep" "$tmp/B" | tee "$tmp/log/submit-B.txt" | sed 's/^/    /'
b_array="$(sed -nE 's/^array job ([0-9]+):.*/\1/p' "$tmp/log/submit-B.txt")"
b_final="$(sed -nE 's/^final job ([0-9]+):.*/\1/p' "$tmp/log/submit-B.txt")"
[ -n "$b_array" ] && [ -n "$b_final" ] || fail "submit printed no array and final job ids"
wait_jobs 180 "$b_array" "$b_final"
expect_completed "B's array" "$b_array" "$tmp/B"
expect_completed "B's final job" "$b_final" "$tmp/B"
log "B: array $b_array (4 tasks) and final job $b_final completed"
compare_out "$tmp/B"
log "B: out/ identical to A ($n_files files, SHA-256)"
expect_nothing_stale "$tmp/B"
# The work was really split: each item built by exactly one array task, all of A's items, and none
# by the final job.
dups="$(built_items "$tmp/B" '*-shard-*' | uniq -d)"
[ -z "$dups" ] || fail "B: items built by two array tasks: $dups"
diff <(built_items "$tmp/A" '*') <(built_items "$tmp/B" '*-shard-*') >"$tmp/diff.txt" ||
  { cat "$tmp/diff.txt" >&2; fail "B: the array tasks did not build exactly A's items (< A, > B)"; }
final_built="$(built_items "$tmp/B" '*' | comm -23 - <(built_items "$tmp/B" '*-shard-*'))"
[ -z "$final_built" ] || fail "B: the final job built per-episode items: $final_built"
for k in 0 1 2 3; do
  f="$tmp/B/.giftprep/slurm/giftprep-${b_array}_$k.out"
  [ -s "$f" ] || fail "B: no log $f"
  echo "    task $k: $(grep '^make:' "$f" | sed 's/; log.*//')"
done
log "B: each item built by one array task; the final job ran only the dataset stages"

# ---------------------------------------------------------------------------------------------
# C: SIGKILL one array task mid-run, check the workspace, resubmit that index alone.

new_workspace C
pick_shard "$tmp/C"
log "C: array of 4 without a final job; task $kill_k (${kill_eps[*]}) is killed mid-run"
c_array="$("$here/submit" -n 4 -c 1 --no-final --parsable --giftprep "$giftprep" "$tmp/C")"
wait_mid_run "$tmp/C" "$kill_k" "${kill_eps[@]}"
sleep 0.5  # into its next item: the first episode's later stages or the second one's replay
kill -KILL "$pid" 2>/dev/null || fail "C: task $kill_k's giftprep (pid $pid) ended before the kill"
log "C: SIGKILLed giftprep pid $pid (task ${c_array}_$kill_k): $holder"
wait_jobs 180 "$c_array"
job_states "$c_array" | sed 's/^/    /'
job_states "$c_array" | grep "ArrayTaskId=$kill_k " | grep -q 'JobState=FAILED' ||
  fail "C: the killed task ${c_array}_$kill_k is not FAILED"
others="$(job_states "$c_array" | grep -v "ArrayTaskId=$kill_k " | grep -v 'JobState=COMPLETED ExitCode=0:0' || true)"
[ -z "$others" ] || fail "C: the other tasks did not complete: $others"

# No corruption: status works; every file under out/ is complete and equal to A's; the killed
# shard's episodes are not all fresh; the other shards' are.
"$giftprep" -w "$tmp/C" status --json >"$tmp/C-status.json" || fail "C: giftprep status failed after the kill"
"$giftprep" -w "$tmp/C" status --explain | sed 's/^/    /'
comm -13 <(digests "$tmp/A" | sort) <(digests "$tmp/C" | sort) >"$tmp/extra.txt"
[ ! -s "$tmp/extra.txt" ] ||
  { cat "$tmp/extra.txt" >&2; fail "C: out/ holds files A does not, or other bytes (above): partial outputs"; }
python3 -c '
import json, sys
killed = set(sys.argv[2:])
states = {}
for line in open(sys.argv[1]):
    r = json.loads(line)
    if r["episode"] is not None:
        states.setdefault(r["episode"], set()).add(r["state"])
bad = [e for e, s in states.items() if e not in killed and s != {"fresh"}]
if bad:
    sys.exit("C: episodes of the completed tasks are not fresh: %s" % bad)
if all(states.get(e) == {"fresh"} for e in killed):
    sys.exit("C: every episode of the killed task is fresh: the kill came too late")
print("    killed task: " + "; ".join("%s %s" % (e, "/".join(sorted(states.get(e, {"?"})))) for e in sorted(killed)))
' "$tmp/C-status.json" "${kill_eps[@]}" || fail "C: wrong states after the kill (above)"
log "C: no corruption: status works, out/ is a subset of A's bytes, only task $kill_k's work is missing" \
  "($(staging_leftovers "$tmp/C" | wc -l) staging leftovers)"

log "C: tools/slurm/submit -n 4 -c 1 --index $kill_k C (that task alone, and the final job)"
read -r c_array2 c_final < <("$here/submit" -n 4 -c 1 --index "$kill_k" --parsable --giftprep "$giftprep" "$tmp/C")
[ -n "${c_final:-}" ] || fail "submit --index printed no final job id"
wait_jobs 180 "$c_array2" "$c_final"
expect_completed "C's resubmitted task" "$c_array2" "$tmp/C"
expect_completed "C's final job" "$c_final" "$tmp/C"
compare_out "$tmp/C"
expect_nothing_stale "$tmp/C"
resubmit_built="$(built_items "$tmp/C" "*-shard-$kill_k-of-4.jsonl" | cut -d' ' -f2 | sort -u)"
[ -z "$(comm -13 <(printf '%s\n' "${kill_eps[@]}" | sort) <(echo "$resubmit_built" | sed '/^$/d'))" ] ||
  fail "C: task $kill_k built episodes of other shards: $resubmit_built"
final_built="$(built_items "$tmp/C" '*' | comm -23 - <(built_items "$tmp/C" '*-shard-*'))"
[ -z "$final_built" ] || fail "C: the final job built per-episode items the resubmitted task should have: $final_built"
leftovers="$(staging_leftovers "$tmp/C")"
[ -z "$leftovers" ] || fail "C: staging leftovers after the final (exclusive) make: $leftovers"
log "C: out/ identical to A after the resubmission ($n_files files, SHA-256)"

# ---------------------------------------------------------------------------------------------
# D: scancel one array task mid-run while the final job waits (afterany): the final job builds
# what the task left and the dataset stages.

new_workspace D
pick_shard "$tmp/D"
log "D: array of 4 + final job; task $kill_k (${kill_eps[*]}) is cancelled mid-run"
read -r d_array d_final < <("$here/submit" -n 4 -c 1 --parsable --giftprep "$giftprep" "$tmp/D")
wait_mid_run "$tmp/D" "$kill_k" "${kill_eps[@]}"
scancel "${d_array}_$kill_k"
log "D: scancel ${d_array}_$kill_k (giftprep pid $pid)"
wait_jobs 180 "$d_array" "$d_final"
job_states "$d_array" | grep "ArrayTaskId=$kill_k " | grep -q 'JobState=CANCELLED' ||
  fail "D: the cancelled task is not CANCELLED: $(job_states "${d_array}_$kill_k")"
expect_completed "D's final job" "$d_final" "$tmp/D"
compare_out "$tmp/D"
expect_nothing_stale "$tmp/D" >/dev/null
final_eps="$(built_items "$tmp/D" '*' | comm -23 - <(built_items "$tmp/D" '*-shard-*') | cut -d' ' -f2 | sort -u)"
[ -n "$final_eps" ] || fail "D: the final job built nothing of the cancelled task's episodes"
[ -z "$(comm -13 <(printf '%s\n' "${kill_eps[@]}" | sort) <(echo "$final_eps"))" ] ||
  fail "D: the final job built episodes outside the cancelled shard: $final_eps"
echo "    final job: $(grep '^make:' "$tmp/D/.giftprep/slurm/giftprep-final-$d_final.out" | sed 's/; log.*//')"
log "D: the final job finished the cancelled task's work; out/ identical to A ($n_files files, SHA-256)"
