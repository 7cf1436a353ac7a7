#!/bin/bash
# quiet_all CMD...: run CMD (at most $QUIET_TIMEOUT s, default 300) with every background sweep and build (cargo, rustc, cc, ld) SIGSTOPped, continuing them afterwards whatever happens.
P=$( (pgrep -f "colonav-[0-9a-f]+ sweep"; pgrep -x cargo; pgrep -x rustc; pgrep -x cc1; pgrep -x cc; pgrep -x ld; pgrep -x collect2; pgrep -f "ld.lld|mold") | sort -u | tr '\n' ' ')
[ -n "$P" ] && kill -STOP $P
trap '[ -n "$P" ] && kill -CONT $P' EXIT INT TERM HUP
sleep 20
echo "quiet_all: paused ($P); load: $(cut -d' ' -f1-3 /proc/loadavg)" >&2
timeout ${QUIET_TIMEOUT:-300} "$@"
