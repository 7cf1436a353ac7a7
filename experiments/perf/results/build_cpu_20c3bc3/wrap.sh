#!/bin/bash
# RUSTC_WRAPPER: user+sys CPU seconds and wall of every rustc invocation that compiles a crate.
log=${BT_CPU_LOG:?}
crate=?; kind=; test=
args=("$@")
for ((i=1;i<${#args[@]};i++)); do
  case "${args[$i]}" in
    --crate-name) crate=${args[$((i+1))]};;
    --crate-type) kind+=${args[$((i+1))]},;;
    --test) test=test,;;
  esac
done
tf=$(mktemp)
/usr/bin/time -q -f "%U %S %e" -o "$tf" "$@"
rc=$?
[ "$crate" != "?" ] && echo "$crate $kind$test $(cat $tf)" >> "$log"
rm -f "$tf"
exit $rc
