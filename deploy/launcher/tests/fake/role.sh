#!/usr/bin/env bash
# A stand-in for imagine-learner, imagine-reward-trainer and imagine-actor (the tests copy it
# under those names). What its n-th start does is line n of $bin/plan-<stem> (the last line
# repeats; no plan = run):
#   run          block until SIGTERM, then exit 3
#   deaf         block and ignore SIGTERM (only SIGKILL ends it)
#   exit:S       print an error line on stderr and exit with status S at once
#   quiet:S      exit with status S at once, printing nothing (last words lost on a full disk)
#   finish       write one metrics row per configured epoch, exit 0
#   rows:E       write E metrics rows (no manifest), then run
#   manifest:E   write checkpoints/manifest.json with epoch E, then run
#   rebuilt:S    as if its binary were rebuilt meanwhile: from now on it answers another wire
#                schema ($bin/schema-<name>), then it exits with status S
# `--wire-schema` prints a fixed schema (all stand-ins are of one build; $bin/schema-<name>
# when it exists) and exits.
# The learner also writes status.txt (the launcher's status line on a terminal).
# Every step is appended to $bin/events as "<pid> <stem> <what>". Only shell builtins run
# after the start, so no forked helper ever carries the role's command line.
set -u
bin=${0%/*}
name=${0##*/}
if [ "$*" = --wire-schema ]; then
  schema=0123456789abcdef
  [ -f "$bin/schema-$name" ] && read -r schema <"$bin/schema-$name"
  echo "$schema"
  exit 0
fi
dir=""
k=0
[ "$name" = imagine-reward-trainer ] && shift # "serve"
while [ $# -gt 0 ]; do
  case "$1" in
    --run-dir) dir=$2; shift 2 ;;
    --actor) k=$2; shift 2 ;;
    *) shift ;;
  esac
done
case $name in
  imagine-learner) stem=learner-0 ;;
  imagine-reward-trainer) stem=reward-trainer-0 ;;
  *) stem=actor-$k ;;
esac
log() { echo "$$ $stem $*" >>"$bin/events"; }

# This is start n: one more than the starts of this stem already in the event file (appends
# of a line are atomic, so a start killed half-way cannot leave a broken count behind).
n=1
if [ -f "$bin/events" ]; then
  while read -r line; do
    [[ $line == *" $stem start "* ]] && n=$((n + 1))
  done <"$bin/events"
fi
action=run
if [ -f "$bin/plan-$stem" ]; then
  i=0
  while read -r line; do
    i=$((i + 1))
    action=$line
    [ "$i" -ge "$n" ] && break
  done <"$bin/plan-$stem"
fi
epochs=3
while read -r key _ value; do
  [ "$key" = epochs ] && epochs=$value
done <"$dir/config.toml"
log "start $n $action"
[ "$stem" = learner-0 ] && echo "epoch 0 cycle $n" >"$dir/status.txt"

rows() {
  echo "epoch,sr_train" >"$dir/metrics/epochs.csv"
  for ((e = 0; e < $1; e++)); do echo "$e,0.0" >>"$dir/metrics/epochs.csv"; done
}
case $action in
  exit:*)
    echo "fake $stem: failing with status ${action#exit:}" >&2
    log "exit ${action#exit:}"
    exit "${action#exit:}"
    ;;
  rebuilt:*)
    echo fedcba9876543210 >"$bin/schema-$name"
    log "exit ${action#rebuilt:}"
    exit "${action#rebuilt:}"
    ;;
  quiet:*)
    log "exit ${action#quiet:}"
    exit "${action#quiet:}"
    ;;
  finish)
    rows "$epochs"
    log "exit 0"
    exit 0
    ;;
  rows:*) rows "${action#rows:}" ;;
  manifest:*)
    echo "{\"epoch\": ${action#manifest:}, \"cycle\": 7, \"learner\": \"learner-7.bin\"}" \
      >"$dir/checkpoints/manifest.json"
    ;;
esac

on_term() {
  local gone=no line
  while read -r line; do
    [[ $line == *" learner-0 exit "* ]] && gone=yes
  done <"$bin/events"
  log "term learner-gone=$gone"
  log "exit 3"
  exit 3
}
if [ "$action" = deaf ]; then
  trap 'log "term ignored"' TERM
else
  trap on_term TERM
fi
log ready
# A builtin read on a fifo nobody writes blocks until a signal; a trapped one interrupts it.
while :; do read -r _ <>"$bin/fifo"; done
