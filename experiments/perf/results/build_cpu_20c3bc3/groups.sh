#!/bin/bash
# CPU seconds of cpu.log summed by crate group. Usage: bash groups.sh [cpu.log]
awk '{c=$3+$4; tot+=c; n=$1; g="other crates (criterion, toml, clap, glam, mcap, object, ...)";
if(n~/^zenoh|^stabby|^schemars|^ron$|^json5|^pest|^serde_yaml|^unsafe_libyaml|^serde_with|^tokio_util|^petgraph|^socket2|^tracing_subscriber|^futures|^flume|^async|^lz4|^uhlc|^keyed_set|^token_cell|^nonempty|^validated|^vec_map|^phf|^secrecy|^git_version|^const_format|^lazy_static|^either|^sharded/) g="zenoh and the crates only it uses (opt-level 1)";
else if(n~/^burn_flex/) g="burn-flex"; else if(n~/^burn/) g="other burn crates";
else if(n~/^rapier|^parry|^nalgebra|^simba|^glamx/) g="rapier3d, parry3d, nalgebra, simba";
else if(n~/^iceoryx/) g="iceoryx2"; else if(n~/^tokio/) g="tokio";
else if(n~/^gemm|^pulp|^macerator|^wide|^half|^seq_macro|^dyn_stack|^raw_cpuid/) g="gemm and SIMD crates";
else if(n=="colonav"||n=="colonav_actors"||n=="_colonav"||n=="integration"||n=="python") g="ours: "n" "$2" (" $5 " s wall)";
else if(n~/^pyo3/) g="pyo3";
else if(n~/^regex|^aho/) g="regex (twice: build scripts at opt-level 0, the run at 1)";
else if(n~/^plotters|^ab_glyph|^ttf|^owned_ttf|^font/) g="plotters and fonts";
else if(n~/^bindgen|^clang|^syn$|^proc_macro|^quote|^serde_derive|_derive$|_macros?$|^darling|^ident_case|^prettyplease/) g="proc macros, bindgen";
s[g]+=c} END{for(g in s) printf "%7.1f  %s\n",s[g],g; printf "%7.1f  %s\n",tot,"TOTAL (rustc user+sys CPU-s)"}' "${1:-$(dirname "$0")/cpu.log}" | sort -n -r
