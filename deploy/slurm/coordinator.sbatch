#!/usr/bin/env bash
# The wvbi coordinator as a Slurm batch job: `wvbi serve` on one node, its address written to a file
# in the job's working directory so that deploy/slurm/workers.sbatch can find it.
#
#   sbatch deploy/slurm/coordinator.sbatch examples/paper.toml [extra `wvbi serve` flags...]
#
# Environment (sbatch passes the submitting shell's environment on; all optional):
#   WVBI_BIN_DIR      folder holding wvbi (default: wvbi from PATH)
#   WVBI_DB           the SQLite store (default: ./wvbi.sqlite). Keep it; a later job
#                     on the same file resumes the campaign. The token lands in $WVBI_DB.token.
#   WVBI_TOKEN_FILE   a token file of your own (default: none, so serve makes/reuses $WVBI_DB.token)
#   WVBI_LISTEN       listen address (default 0.0.0.0:0 = all interfaces, a free port)
#   WVBI_ADVERTISE_HOST  host name workers use (default: the bound host, or this node's Slurm name
#                     when the bound host is a wildcard, plus .$WVBI_ADVERTISE_DOMAIN if that is set:
#                     with TLS, the name must match the certificate, e.g. a *.$WVBI_ADVERTISE_DOMAIN SAN)
#   WVBI_TLS_CERT, WVBI_TLS_KEY  PEM files; the address becomes https://
#   WVBI_INSECURE=1   allow plain http on a non-loopback address (a trusted cluster network only)
#   WVBI_ADDR_FILE    where the address goes (default: ./wvbi-coordinator.addr)
#   WVBI_START_TIMEOUT  seconds to wait for serve to print its address (default 900)
#
# The address file has two lines: the URL (http://node:port or https://node:port) and the job id.
# It is written atomically once serve is listening and removed when this job ends.
#
#SBATCH --job-name=wvbi-coord
#SBATCH --ntasks=1
#SBATCH --cpus-per-task=1
#SBATCH --time=7-00:00:00
#SBATCH --output=%x-%j.out

set -euo pipefail
# plain logs in the job output files (the binaries log with tracing, which honours NO_COLOR)
export NO_COLOR=${NO_COLOR:-1}

if [[ $# -lt 1 ]]; then
    echo "usage: sbatch coordinator.sbatch CAMPAIGN.toml [wvbi serve flags...]" >&2
    exit 2
fi
campaign=$1
shift

# the job's working directory: sbatch --chdir, by default the submit directory
work_dir=$PWD
job_id=${SLURM_JOB_ID:-local}
if [[ -n ${WVBI_BIN_DIR:-} ]]; then
    wvbi=$WVBI_BIN_DIR/wvbi
else
    wvbi=$(command -v wvbi) || { echo "wvbi not found: set WVBI_BIN_DIR" >&2; exit 2; }
fi
db=${WVBI_DB:-$work_dir/wvbi.sqlite}
listen=${WVBI_LISTEN:-0.0.0.0:0}
addr_file=${WVBI_ADDR_FILE:-$work_dir/wvbi-coordinator.addr}
start_timeout=${WVBI_START_TIMEOUT:-900}
stdout_file=$work_dir/wvbi-coord-$job_id.stdout

args=(serve "$campaign" --listen "$listen" --db "$db")
if [[ -n ${WVBI_TOKEN_FILE:-} ]]; then
    args+=(--token-file "$WVBI_TOKEN_FILE")
fi
scheme=http
if [[ -n ${WVBI_TLS_CERT:-} || -n ${WVBI_TLS_KEY:-} ]]; then
    if [[ -z ${WVBI_TLS_CERT:-} || -z ${WVBI_TLS_KEY:-} ]]; then
        echo "WVBI_TLS_CERT and WVBI_TLS_KEY go together" >&2
        exit 2
    fi
    args+=(--tls-cert "$WVBI_TLS_CERT" --tls-key "$WVBI_TLS_KEY")
    scheme=https
else
    case $listen in
        127.*|localhost:*|\[::1\]:*) ;;
        *)
            if [[ ${WVBI_INSECURE:-0} != 1 ]]; then
                echo "listening on $listen without TLS: set WVBI_TLS_CERT/WVBI_TLS_KEY, or WVBI_INSECURE=1 on a trusted network" >&2
                exit 2
            fi
            args+=(--insecure)
            ;;
    esac
fi
args+=("$@")

rm -f -- "$addr_file"
# shellcheck disable=SC2317 # called by the EXIT trap
cleanup() {
    # Only remove the address file if it is still ours (a newer coordinator may have replaced it).
    if [[ -f $addr_file ]] && [[ $(sed -n 2p "$addr_file" 2>/dev/null) == "$job_id" ]]; then
        rm -f -- "$addr_file"
    fi
}
trap cleanup EXIT

echo "$(date -Is) wvbi-coord job $job_id on ${SLURMD_NODENAME:-$(hostname)}: $wvbi ${args[*]}" >&2
"$wvbi" "${args[@]}" >"$stdout_file" &
pid=$!
# Slurm signals every process of the job on scancel/time limit; also pass on a signal sent to this
# shell alone (scancel --batch). The store is kill -9 safe, so nothing depends on a clean stop.
trap 'kill -TERM "$pid" 2>/dev/null || true' TERM INT

deadline=$((SECONDS + start_timeout))
bound=
while [[ -z $bound ]]; do
    if [[ -s $stdout_file ]] && [[ $(wc -l <"$stdout_file") -ge 1 ]]; then
        bound=$(head -n 1 "$stdout_file")
        break
    fi
    if ! kill -0 "$pid" 2>/dev/null; then
        rc=0
        wait "$pid" || rc=$?
        echo "wvbi serve exited ($rc) before printing its address" >&2
        exit "$rc"
    fi
    if ((SECONDS > deadline)); then
        echo "wvbi serve printed no address within ${start_timeout}s" >&2
        kill -TERM "$pid" 2>/dev/null || true
        wait "$pid" || true
        exit 1
    fi
    sleep 1
done

# bound is host:port, [v6]:port or 0.0.0.0:port
port=${bound##*:}
host=${bound%:*}
if [[ -n ${WVBI_ADVERTISE_HOST:-} ]]; then
    host=$WVBI_ADVERTISE_HOST
elif [[ $host == 0.0.0.0 || $host == "[::]" || $host == "::" ]]; then
    host=${SLURMD_NODENAME:-$(hostname -s)}${WVBI_ADVERTISE_DOMAIN:+.$WVBI_ADVERTISE_DOMAIN}
fi
url=$scheme://$host:$port
printf '%s\n%s\n' "$url" "$job_id" >"$addr_file.tmp.$job_id"
mv -f -- "$addr_file.tmp.$job_id" "$addr_file"
echo "$(date -Is) coordinator listening on $bound; workers use $url (written to $addr_file)" >&2

rc=0
wait "$pid" || rc=$?
# A trapped signal interrupts `wait` (status > 128): wait again, for serve itself and its own status.
while ((rc > 128)) && kill -0 "$pid" 2>/dev/null; do
    rc=0
    wait "$pid" || rc=$?
done
if ((rc > 128)); then
    again=0
    wait "$pid" 2>/dev/null || again=$?
    ((again == 127)) || rc=$again    # 127: its status was the one already read
fi
echo "$(date -Is) wvbi serve exited with $rc" >&2
exit "$rc"
