#!/bin/sh
# Stops the daemons tests/slurm/cluster-up.sh started: TERM, up to 10 s to exit, then KILL.
for d in slurmd slurmctld munged; do pkill -x "$d" 2>/dev/null || true; done
for i in $(seq 1 20); do
  pgrep -x slurmd >/dev/null || pgrep -x slurmctld >/dev/null || pgrep -x munged >/dev/null || exit 0
  sleep 0.5
done
for d in slurmd slurmctld munged; do pkill -9 -x "$d" 2>/dev/null || true; done
exit 0
