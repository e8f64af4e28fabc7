#!/bin/sh
# A sweep as a Slurm job array on a single-node cluster: one task cancelled mid-cell, the array
# resubmitted, the merge after it; every cell in results.csv once, no finished cell run twice.
set -e
G=${GROVE:?path to the grove binary}
work=${WORK:?scratch folder}
rm -rf "$work"; mkdir -p "$work"; cd "$work"
out="$work/sweep"
cat > array.sh <<ARRAY
#!/bin/sh
#SBATCH --array=0-3
#SBATCH --cpus-per-task=1
#SBATCH --output=task-%A_%a.out
exec $G sweep --env cartpole --n-mcts 8,16 --seeds 2 --budget 150000sims --threads 1 --out $out --cell \$SLURM_ARRAY_TASK_ID
ARRAY
wait_job() { while squeue -h -j "$1" 2>/dev/null | grep -q .; do sleep 0.5; done; }
first=$(sbatch --parsable array.sh)
# Cancel task 1 once it is running (mid-cell).
for i in $(seq 1 60); do
  squeue -h -j "${first}_1" -o %T 2>/dev/null | grep -q RUNNING && break; sleep 0.25
done
sleep 1
scancel "${first}_1"
wait_job "$first"
[ -f "$out/cells/"*"/summary.json" ] 2>/dev/null || true
second=$(sbatch --parsable array.sh)
merge=$(sbatch --parsable --dependency=afterany:"$second" --output=merge.out --wrap "$G sweep merge $out")
wait_job "$second"; wait_job "$merge"
echo "first=$first second=$second merge=$merge"
# Every cell in results.csv once.
rows=$(tail -n +2 "$out/results.csv" | wc -l)
col=$(head -1 "$out/results.csv" | tr , '\n' | grep -n '^cell$' | cut -d: -f1)
cells=$(tail -n +2 "$out/results.csv" | cut -d, -f"$col" | sort -u | wc -l)
[ "$rows" = 4 ] && [ "$cells" = 4 ] || { echo "results.csv has $rows rows, $cells cells"; cat "$out/results.csv"; exit 1; }
# The resubmitted array ran only the cancelled cell; the finished ones were skipped.
ran=$(cat task-"$second"_*.out | grep -c "^1 cell(s) run" || true)
skipped=$(cat task-"$second"_*.out | grep -c "^0 cell(s) run, 1 skipped" || true)
echo "second array: $ran ran, $skipped skipped"
[ "$ran" = 1 ] && [ "$skipped" = 3 ] || { cat task-"$second"_*.out; exit 1; }
echo "slurm array test: ok"
