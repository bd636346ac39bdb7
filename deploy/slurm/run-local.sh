#!/usr/bin/env bash
# A whole campaign through a one-node Slurm on this machine: sets Slurm up as deploy/README.md
# ("A one-node Slurm on this machine") describes (Debian's slurm-wlm and munge, daemons run by hand as
# root), submits deploy/slurm/coordinator.sbatch and deploy/slurm/workers.sbatch, waits for both to end,
# prints `wvbi status`, and stops the daemons it started by the PIDs in their pidfiles.
#
#   deploy/slurm/run-local.sh examples/quick.toml     # from the repository root, as root
#   deploy/slurm/run-local.sh --check                 # only Slurm: set up, run a dummy job, stop
#
# Environment (all optional):
#   WVBI_BIN_DIR        folder with wvbi and wvbi-worker (default: target/release)
#   WVBI_RUN_DIR        submit directory: store, token, address file, job logs
#                       (default: target/slurm-local/<campaign name>); reusing it resumes
#   WVBI_WORKERS        worker tasks (default 1)
#   WVBI_WORKER_CPUS    CPUs (= threads) per worker (default: the node's CPUs less one for the
#                       coordinator, at least 1)
#   WVBI_TIMEOUT        seconds to wait for the campaign (default 7200); then everything is cancelled
#   WVBI_KEEP_DAEMONS=1 leave the daemons this script started running
#   WVBI_SLURM_CONF_FORCE=1  replace an /etc/slurm/slurm.conf that this script did not write
#   WVBI_NO_INSTALL=1   never install packages: stop and name the missing ones instead
#
# Prerequisites, checked before anything is installed or started: root, the built binaries
# (cargo build --release --bin wvbi --bin wvbi-worker; about 4-5 min the first time on two cores),
# the campaign file, and Debian's slurm-wlm and munge (installed with apt-get if missing, after
# saying so, unless WVBI_NO_INSTALL=1).
set -euo pipefail

script_dir=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
conf=/etc/slurm/slurm.conf
marker="# written by wvbi deploy/slurm/run-local.sh"
munge_pidfile=/run/munge/munged.pid
ctld_pidfile=/run/slurm/slurmctld.pid
slurmd_pidfile=/run/slurm/slurmd.pid
jobcomp_log=/var/log/slurm/jobcomp.log

log() { echo "run-local: $*" >&2; }
die() { log "$*"; exit 1; }

usage() {
    sed -n '2,27p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//' >&2
    exit 2
}

[[ $# -eq 1 ]] || usage
mode=campaign
case $1 in
    -h|--help) usage ;;
    --check) mode=check ;;
    *) campaign=$1 ;;
esac
[[ $(id -u) -eq 0 ]] || die "must run as root (it installs packages and starts munged, slurmctld and slurmd)"

# --- the daemons this script started, stopped at exit by their pidfiles ------------------------
started=()        # "name:pidfile", in start order
our_jobs=()

pid_of() {        # pidfile expected-comm -> the pid if that process is alive and is what we expect
    local pidfile=$1 comm=$2 pid
    [[ -s $pidfile ]] || return 1
    pid=$(tr -dc 0-9 <"$pidfile")
    [[ -n $pid ]] && kill -0 "$pid" 2>/dev/null || return 1
    [[ $(cat "/proc/$pid/comm" 2>/dev/null) == "$comm" ]] || return 1
    echo "$pid"
}

stop_daemon() {   # name pidfile
    local name=$1 pidfile=$2 pid i
    pid=$(pid_of "$pidfile" "$name") || { log "$name: not running (pidfile $pidfile)"; return 0; }
    log "stopping $name (pid $pid from $pidfile)"
    kill -TERM "$pid" 2>/dev/null || true
    for ((i = 0; i < 30; i++)); do
        kill -0 "$pid" 2>/dev/null || return 0
        sleep 1
    done
    log "$name (pid $pid) still running after 30 s: SIGKILL"
    kill -KILL "$pid" 2>/dev/null || true
}

in_queue() { squeue -h -j "$1" 2>/dev/null | grep -q .; }

stop_jobs() {     # job ids: SIGTERM first (workers hand their leases back and exit 0), then scancel
    # (a plain scancel gives a step only KillWait seconds between SIGTERM and SIGKILL)
    local j i left
    for j in "$@"; do
        in_queue "$j" || continue
        log "SIGTERM to job $j"
        if [[ $j == "${coord:-}" ]]; then
            # serve runs in the batch step itself: signal the batch shell (it passes TERM on) too
            scancel --full --signal=TERM "$j" 2>/dev/null || true
        else
            # workers run as srun steps; signalling only the steps lets them exit 0 (COMPLETED)
            scancel --signal=TERM "$j" 2>/dev/null || true
        fi
    done
    for ((i = 0; i < 150; i++)); do
        left=
        for j in "$@"; do in_queue "$j" && left+=" $j"; done
        [[ -n $left ]] || return 0
        sleep 1
    done
    log "still running after 150 s:$left; scancel"
    for j in $left; do scancel "$j" 2>/dev/null || true; done
    for ((i = 0; i < 60; i++)); do
        left=
        for j in "$@"; do in_queue "$j" && left+=" $j"; done
        [[ -n $left ]] || return 0
        sleep 1
    done
}

cleanup() {
    local rc=$? i
    trap - EXIT INT TERM
    if ((${#our_jobs[@]})) && command -v scancel >/dev/null; then
        stop_jobs "${our_jobs[@]}"
    fi
    if [[ ${WVBI_KEEP_DAEMONS:-0} == 1 ]]; then
        ((${#started[@]})) && log "leaving running: ${started[*]%%:*}"
    else
        for ((i = ${#started[@]} - 1; i >= 0; i--)); do
            stop_daemon "${started[i]%%:*}" "${started[i]#*:}"
        done
    fi
    exit "$rc"
}
trap cleanup EXIT
trap 'exit 130' INT
trap 'exit 143' TERM

# --- 0. prerequisites, before anything is installed or started ---------------------------------
if [[ $mode == campaign ]]; then
    [[ -f $campaign ]] || die "no campaign file $campaign"
    bin_dir=${WVBI_BIN_DIR:-target/release}
    bin_dir=$(cd "$bin_dir" 2>/dev/null && pwd) || die "no binary folder ${WVBI_BIN_DIR:-target/release}: build both binaries first (cargo build --release --bin wvbi --bin wvbi-worker)"
    [[ -x $bin_dir/wvbi && -x $bin_dir/wvbi-worker ]] || die "$bin_dir lacks wvbi or wvbi-worker: build both first (cargo build --release --bin wvbi --bin wvbi-worker)"
fi
missing=()
command -v slurmctld >/dev/null && command -v slurmd >/dev/null || missing+=(slurm-wlm)
command -v munged >/dev/null || missing+=(munge)

# --- 1. packages --------------------------------------------------------------------------------
if ((${#missing[@]})); then
    [[ ${WVBI_NO_INSTALL:-0} != 1 ]] || die "missing packages: ${missing[*]} (WVBI_NO_INSTALL=1: not installing; apt-get install ${missing[*]})"
    command -v apt-get >/dev/null || die "missing packages: ${missing[*]}, and no apt-get to install them with; install Slurm (slurmctld, slurmd) and munge by hand"
    log "will install with apt-get (Debian packages and their dependencies): ${missing[*]}; set WVBI_NO_INSTALL=1 to stop here instead"
    apt-get update -q
    DEBIAN_FRONTEND=noninteractive apt-get install -y -q "${missing[@]}"
fi

# --- 2. munge -----------------------------------------------------------------------------------
if [[ ! -s /etc/munge/munge.key ]]; then
    log "creating /etc/munge/munge.key"
    if command -v mungekey >/dev/null; then
        mungekey --create --keyfile=/etc/munge/munge.key
    else
        dd if=/dev/urandom of=/etc/munge/munge.key bs=1 count=1024 status=none
    fi
    chown munge: /etc/munge/munge.key
    chmod 0400 /etc/munge/munge.key
fi
mkdir -p /run/munge
chown munge: /run/munge
chmod 0755 /run/munge
if pid=$(pid_of "$munge_pidfile" munged); then
    log "munged already running (pid $pid)"
else
    log "starting munged"
    su -s /bin/sh munge -c /usr/sbin/munged
    started+=("munged:$munge_pidfile")
    for ((i = 0; i < 20; i++)); do pid_of "$munge_pidfile" munged >/dev/null && break; sleep 0.5; done
fi
munge -n | unmunge >/dev/null || die "munge -n | unmunge failed"

# --- 3. folders ---------------------------------------------------------------------------------
mkdir -p /var/spool/slurmctld /var/spool/slurmd /var/log/slurm /run/slurm
chown slurm: /var/spool/slurmctld /var/log/slurm /run/slurm

# --- 4. slurm.conf ------------------------------------------------------------------------------
host=$(hostname -s)
node_line=$(slurmd -C | head -n 1)
[[ $node_line == NodeName=* ]] || die "slurmd -C printed no node line: $node_line"
node_cpus=$(sed -n 's/.* CPUs=\([0-9]*\).*/\1/p' <<<"$node_line")
if [[ -e $conf ]] && ! grep -qxF "$marker" "$conf" && [[ ${WVBI_SLURM_CONF_FORCE:-0} != 1 ]]; then
    die "$conf exists and was not written by this script; set WVBI_SLURM_CONF_FORCE=1 to replace it"
fi
new_conf=$(cat <<EOF
$marker
ClusterName=wvbi-local
SlurmctldHost=$host
AuthType=auth/munge
CredType=cred/munge
SlurmUser=slurm
SlurmdUser=root
StateSaveLocation=/var/spool/slurmctld
SlurmdSpoolDir=/var/spool/slurmd
SlurmctldPidFile=$ctld_pidfile
SlurmdPidFile=$slurmd_pidfile
SlurmctldLogFile=/var/log/slurm/slurmctld.log
SlurmdLogFile=/var/log/slurm/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
MpiDefault=none
MailProg=/bin/true
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/filetxt
JobCompLoc=$jobcomp_log
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
ReturnToService=2
KillWait=30
$node_line
PartitionName=local Nodes=ALL Default=YES MaxTime=INFINITE State=UP
EOF
)
if [[ ! -e $conf ]] || [[ $(cat "$conf") != "$new_conf" ]]; then
    if pid_of "$ctld_pidfile" slurmctld >/dev/null || pid_of "$slurmd_pidfile" slurmd >/dev/null; then
        die "Slurm is running with another $conf; stop it first"
    fi
    log "writing $conf"
    printf '%s\n' "$new_conf" >"$conf"
fi

# --- 5. slurmctld, slurmd -----------------------------------------------------------------------
if pid=$(pid_of "$ctld_pidfile" slurmctld); then
    log "slurmctld already running (pid $pid)"
else
    log "starting slurmctld"
    slurmctld
    started+=("slurmctld:$ctld_pidfile")
fi
if pid=$(pid_of "$slurmd_pidfile" slurmd); then
    log "slurmd already running (pid $pid)"
else
    log "starting slurmd"
    slurmd
    started+=("slurmd:$slurmd_pidfile")
fi
state=
for ((i = 0; i < 60; i++)); do
    state=$(sinfo -h -N -n "$host" -o %T 2>/dev/null | head -n 1 || true)
    [[ $state == idle* || $state == mixed* || $state == allocated* ]] && break
    if [[ $state == down* || $state == drain* ]] && ((i == 10)); then
        scontrol update nodename="$host" state=resume 2>/dev/null || true
    fi
    sleep 1
done
[[ $state == idle* || $state == mixed* || $state == allocated* ]] ||
    die "node $host is not up after 60 s (state '${state:-none}'); see /var/log/slurm/"
log "Slurm up: node $host ($node_cpus CPUs) $state"

# --- jobs ---------------------------------------------------------------------------------------
job_state() {   # job id -> its final state from the jobcomp log, or nothing
    grep -o "JobId=$1 .*" "$jobcomp_log" 2>/dev/null | tail -n 1 | sed -n 's/.*JobState=\([A-Z_]*\).*/\1/p'
}
job_exit() {
    grep -o "JobId=$1 .*" "$jobcomp_log" 2>/dev/null | tail -n 1 | sed -n 's/.*ExitCode=\([0-9:]*\).*/\1/p'
}
if [[ $mode == check ]]; then
    run_dir=${WVBI_RUN_DIR:-$PWD/target/slurm-local/check}
    mkdir -p "$run_dir"
    job=$(sbatch --parsable --chdir="$run_dir" --output="$run_dir/check-%j.out" --wrap 'sleep 1; hostname')
    our_jobs+=("$job")
    log "submitted check job $job"
    for ((i = 0; i < 120; i++)); do in_queue "$job" || break; sleep 1; done
    in_queue "$job" && die "check job $job still queued after 120 s"
    sleep 1
    state=$(job_state "$job")
    log "check job $job: ${state:-unknown} (exit $(job_exit "$job")), output: $(cat "$run_dir/check-$job.out" 2>/dev/null)"
    [[ $state == COMPLETED ]] || die "check job $job did not complete"
    log "Slurm check passed"
    exit 0
fi

# --- the campaign -------------------------------------------------------------------------------
campaign=$(cd "$(dirname "$campaign")" && pwd)/$(basename "$campaign")
name=$(basename "$campaign" .toml)
run_dir=${WVBI_RUN_DIR:-$PWD/target/slurm-local/$name}
mkdir -p "$run_dir"
run_dir=$(cd "$run_dir" && pwd)
db=$run_dir/wvbi.sqlite
addr_file=$run_dir/wvbi-coordinator.addr
workers=${WVBI_WORKERS:-1}
worker_cpus=${WVBI_WORKER_CPUS:-$((node_cpus > 1 ? node_cpus - 1 : 1))}
timeout=${WVBI_TIMEOUT:-7200}
if ((1 + workers * worker_cpus > node_cpus)); then
    log "warning: 1 + $workers x $worker_cpus CPUs > the node's $node_cpus: some workers will wait for CPUs"
fi

rm -f -- "$addr_file"
# Only loopback on one node: no TLS needed, nothing listens beyond this machine.
export WVBI_BIN_DIR=$bin_dir WVBI_DB=$db WVBI_ADDR_FILE=$addr_file
export WVBI_LISTEN=127.0.0.1:0 WVBI_ADVERTISE_HOST=127.0.0.1
coord=$(sbatch --parsable --chdir="$run_dir" --time=UNLIMITED \
    "$script_dir/coordinator.sbatch" "$campaign")
our_jobs+=("$coord")
log "coordinator job $coord: wvbi serve $campaign --db $db"
# No --dependency=after: here (on a cluster, do use it): the scheduler would only release the
# workers on its next pass, ~30 s later. Submitted second, they start after the coordinator and
# wait for the address file that this coordinator job writes.
export WVBI_COORD_JOBID=$coord
wjob=$(sbatch --parsable --chdir="$run_dir" \
    --ntasks="$workers" --cpus-per-task="$worker_cpus" --time=UNLIMITED \
    "$script_dir/workers.sbatch")
our_jobs+=("$wjob")
log "workers job $wjob: $workers x $worker_cpus threads"

deadline=$((SECONDS + timeout))
next_status=$((SECONDS + 60))
failed=
coord_done_at=
workers_done_at=
workers_stopped=
grace=120
while in_queue "$coord" || in_queue "$wjob"; do
    if ((SECONDS > deadline)); then
        failed="timeout after ${timeout}s"
        break
    fi
    if ! in_queue "$coord"; then
        sleep 2
        cs=$(job_state "$coord")
        if [[ $cs != COMPLETED ]]; then
            failed="coordinator job $coord ended: ${cs:-unknown} $(job_exit "$coord")"
            break
        fi
        # The campaign is complete; workers normally notice and exit 0 by themselves.
        coord_done_at=${coord_done_at:-$SECONDS}
        if [[ -z $workers_stopped ]] && ((SECONDS - coord_done_at > grace)) && in_queue "$wjob"; then
            log "coordinator done, workers still running after ${grace}s: stopping them"
            workers_stopped=1
            stop_jobs "$wjob"
        fi
    elif ! in_queue "$wjob"; then
        sleep 2
        in_queue "$coord" || continue
        ws=$(job_state "$wjob")
        if [[ $ws != COMPLETED ]]; then
            failed="workers job $wjob ended while the coordinator runs: ${ws:-unknown} $(job_exit "$wjob")"
            break
        fi
        # Workers exit 0 once the campaign is complete: the coordinator should follow shortly.
        workers_done_at=${workers_done_at:-$SECONDS}
        if ((SECONDS - workers_done_at > grace)); then
            failed="workers done but coordinator job $coord still running after ${grace}s"
            break
        fi
    fi
    if ((SECONDS > next_status)) && [[ -s $addr_file ]]; then
        "$bin_dir/wvbi" status --db "$db" 2>/dev/null | head -n 20 >&2 || true
        next_status=$((SECONDS + 60))
    fi
    sleep 5
done
sleep 1
if [[ -n $failed ]]; then
    log "FAILED: $failed"
    log "logs: $run_dir/wvbi-coord-$coord.out, $run_dir/wvbi-workers-$wjob.out, /var/log/slurm/"
    stop_jobs "$wjob" "$coord"
fi

cs=$(job_state "$coord") ws=$(job_state "$wjob")
log "coordinator job $coord: ${cs:-unknown} (exit $(job_exit "$coord")); workers job $wjob: ${ws:-unknown} (exit $(job_exit "$wjob"))"
# serve also exits 0 on SIGTERM: COMPLETED alone does not prove the campaign complete.
if [[ -z $failed && $cs == COMPLETED ]]; then
    json=$("$bin_dir/wvbi" status --db "$db" --json 2>/dev/null || true)
    open=0
    for k in waiting ready leased; do
        n=$(grep -o "\"$k\":[0-9]*" <<<"$json" | head -n 1 | cut -d: -f2)
        open=$((open + ${n:-0}))
    done
    if [[ -z $json ]]; then
        failed="wvbi status --json printed nothing"
    elif ((open > 0)); then
        failed="the coordinator ended with $open open jobs"
    fi
    [[ -n $failed ]] && log "FAILED: $failed"
fi
echo "== wvbi status --db $db"
"$bin_dir/wvbi" status --db "$db" || true
[[ -z $failed && $cs == COMPLETED ]] || exit 1
[[ $ws == COMPLETED || -n $workers_stopped ]] || exit 1
log "campaign complete; results: $bin_dir/wvbi results --db $db --csv"
