#!/usr/bin/env bash
# wvbi workers as a Slurm batch job. Each task is one `wvbi-worker` using all the CPUs of its task.
# Submit from (or --chdir to) the same directory as coordinator.sbatch: they meet through files there.
# Run them as tasks of one job, or as a job array of independent one-task jobs (easier to schedule):
#
#   sbatch -n 8 -c 16 deploy/slurm/workers.sbatch            # 8 workers x 16 threads, one job
#   sbatch --array=1-8 -c 16 deploy/slurm/workers.sbatch     # 8 one-worker jobs
#   sbatch --dependency=after:$COORD_JOB ...                 # start once the coordinator has started
#
# Extra arguments are passed on to wvbi-worker. Workers are stateless: submit more at any time, cancel
# any at any time (scancel sends SIGTERM: a worker stops taking work, hands its leases back and exits
# 0). `--signal=TERM@120` below does the same 120 s before the time limit, so no lease waits for its
# timeout; resubmit to go on.
#
# Environment (all optional):
#   WVBI_BIN_DIR      folder holding wvbi-worker (default: from PATH)
#   WVBI_ADDR_FILE    the coordinator's address file (default: ./wvbi-coordinator.addr)
#   WVBI_COORDINATOR  the coordinator URL; overrides the address file
#   WVBI_COORD_JOBID  only accept an address file written by this coordinator job (skips stale files)
#   WVBI_DB           the coordinator's store, to find its token (default: ./wvbi.sqlite)
#   WVBI_TOKEN_FILE   token file (default: $WVBI_DB.token, written by the coordinator on first start)
#   WVBI_CA           PEM of a private CA when the coordinator uses TLS
#   WVBI_CACHE_MB     record cache size per worker
#   WVBI_WAIT_S       seconds to wait for the address and token files (default 1800)
#
#SBATCH --job-name=wvbi-workers
#SBATCH --ntasks=1
#SBATCH --cpus-per-task=4
#SBATCH --time=12:00:00
#SBATCH --signal=TERM@120
#SBATCH --output=%x-%j.out

set -euo pipefail
# plain logs in the job output files (the binaries log with tracing, which honours NO_COLOR)
export NO_COLOR=${NO_COLOR:-1}

# the job's working directory: sbatch --chdir, by default the submit directory
work_dir=$PWD
if [[ -n ${WVBI_BIN_DIR:-} ]]; then
    worker=$WVBI_BIN_DIR/wvbi-worker
else
    worker=$(command -v wvbi-worker) || { echo "wvbi-worker not found: set WVBI_BIN_DIR" >&2; exit 2; }
fi
addr_file=${WVBI_ADDR_FILE:-$work_dir/wvbi-coordinator.addr}
db=${WVBI_DB:-$work_dir/wvbi.sqlite}
token_file=${WVBI_TOKEN_FILE:-$db.token}
wait_s=${WVBI_WAIT_S:-1800}
cpus=${SLURM_CPUS_PER_TASK:-1}

deadline=$((SECONDS + wait_s))
url=${WVBI_COORDINATOR:-}
while [[ -z $url ]]; do
    if [[ -s $addr_file ]]; then
        file_url=$(sed -n 1p "$addr_file")
        file_job=$(sed -n 2p "$addr_file")
        if [[ -z ${WVBI_COORD_JOBID:-} || $file_job == "$WVBI_COORD_JOBID" ]]; then
            url=$file_url
            break
        fi
    fi
    if ((SECONDS > deadline)); then
        echo "no coordinator address in $addr_file after ${wait_s}s" >&2
        exit 1
    fi
    sleep 5
done
while [[ ! -s $token_file ]]; do
    if ((SECONDS > deadline)); then
        echo "no token file $token_file after ${wait_s}s" >&2
        exit 1
    fi
    sleep 5
done

args=(--coordinator "$url" --token-file "$token_file" --threads "$cpus")
if [[ -n ${WVBI_CA:-} ]]; then
    args+=(--ca "$WVBI_CA")
fi
if [[ -n ${WVBI_CACHE_MB:-} ]]; then
    args+=(--cache-mb "$WVBI_CACHE_MB")
fi
args+=("$@")

echo "$(date -Is) job ${SLURM_JOB_ID:-local}: ${SLURM_NTASKS:-1} worker(s) x $cpus threads -> $url" >&2
# srun does not inherit --cpus-per-task from sbatch (Slurm >= 22.05): ask again. Each task names
# itself after the job, its rank and its node; exec lets the worker receive Slurm's signals itself.
# shellcheck disable=SC2016 # expanded by the task's shell, per task
srun --kill-on-bad-exit=0 --cpus-per-task="$cpus" \
    bash -c 'exec "$0" --name "slurm-${SLURM_JOB_ID}-${SLURM_PROCID}-$(hostname -s)" "$@"' \
    "$worker" "${args[@]}"
