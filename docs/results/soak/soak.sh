#!/bin/sh
# 1,000,000 decisions (n = 16: 16 M simulations) on CartPole and MountainCar, one per core, with
# resident memory sampled every 10 s.
out=/tmp/soak; rm -rf $out; mkdir -p $out
G=/work/main/target/release/grove
for env in cartpole mountaincar; do
  $G train --env $env --n-mcts 16 --budget 16000000sims --seed 0 --threads 1 --quiet --out $out/$env > $out/$env.log 2>&1 &
  echo $! > $out/$env.pid
done
echo "t_s,env,rss_kib" > $out/rss.csv
start=$(date +%s)
while true; do
  alive=0
  for env in cartpole mountaincar; do
    pid=$(cat $out/$env.pid)
    if [ -e /proc/$pid/status ]; then
      alive=1
      rss=$(awk '/VmRSS/ {print $2}' /proc/$pid/status)
      echo "$(( $(date +%s) - start )),$env,$rss" >> $out/rss.csv
    fi
  done
  [ $alive = 0 ] && break
  sleep 10
done
echo done > $out/DONE
