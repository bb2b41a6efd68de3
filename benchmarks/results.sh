#!/usr/bin/env bash
# The runs behind docs/results.md (Tables 1-4 in simulation). Each run is resumable: start the
# script again after an interruption and every finished scene is kept. Then
#   .venv/bin/python benchmarks/make_results.py       # writes docs/results.md from out/results/
# (after a partial rerun, the runs not in out/results keep their old sections, marked "carried over")
# Usage: bash benchmarks/results.sh [RUN ...]   (default: all runs, in this order)
# Environment: WORKERS (default 2), SCENES (single, default 49), EPISODES (clutter, default 10).
# out/results/RUN.commit names the commit of the code behind RUN: written only after its
# commands exited 0 (a refused or failed run keeps the file it had, or none); a run resumed
# from a folder that existed before says so on a second line, with the commit of the session
# before where one finished (review 42 D2). A run that ran nothing (a finished folder, merely
# re-summarised: its record files, scenes/*.json or stress's attempts.jsonl, are unchanged)
# keeps its RUN.commit as it was, or none: its records were made at that commit, not at HEAD
# (review 43 D1).
set -euo pipefail
cd "$(dirname "$0")/.."
GG=".venv/bin/gentlegrasp"
W="${WORKERS:-2}"
N="${SCENES:-49}"
E="${EPISODES:-10}"
OUT=out/results
ALL=(table1_pybullet table1_mujoco single_pybullet single_mujoco depth_pybullet depth_mujoco
     clutter_pybullet clutter_mujoco stress_pybullet stress_mujoco
     stability_pybullet stability_mujoco stability_clutter_pybullet stability_clutter_mujoco)
runs=("$@")
[ ${#runs[@]} -gt 0 ] || runs=("${ALL[@]}")
three_scorers=(--scorer fge --scorer eq8 --scorer rerank)
three_maps=(--estimator pix2stiffness --estimator oracle=ground_truth --estimator blind=constant)
records() {  # the record files of run folder $1 (one cksum line each): a session that ran
  # anything adds or changes one (attempts.jsonl of an evaluation is rewritten by every
  # re-summary, so only its scenes count); nothing for a folder without records (table1)
  if [ -d "$1/scenes" ]; then
    find "$1/scenes" -maxdepth 1 -type f -name '*.json' -exec cksum {} + | sort
  elif [ -f "$1/attempts.jsonl" ]; then
    cksum "$1/attempts.jsonl"
  fi
}
for r in "${runs[@]}"; do
  mkdir -p "$OUT"
  commit="$(git rev-parse --short HEAD 2>/dev/null || true)"  # the code behind the run
  before=""  # a resumed run: what its folder's earlier sessions are known to have run at
  had=""  # the records the folder held before this session
  if [ -e "$OUT/$r" ]; then
    had="$(records "$OUT/$r")"
    before="$(head -n 1 "$OUT/$r.commit" 2>/dev/null || true)"
    before="resumed at $commit; the folder existed before, last finished at ${before:-a commit not recorded}"
  fi
  case "$r" in
    table1_pybullet|table1_mujoco)
      b="${r#table1_}"
      $GG generate --backend "$b" --split unknown --scenes 200 --mode mixed --items-per-scene 5 \
        --size 256 --seed 2 --out "$OUT/data_unknown_$b" --no-progress
      $GG generate --backend "$b" --split train --scenes 100 --mode mixed --items-per-scene 5 \
        --size 256 --seed 1 --out "$OUT/data_train_$b" --no-progress
      $GG evaluate stiffness --data "$OUT/data_unknown_$b" --train-data "$OUT/data_train_$b" \
        --out "$OUT/$r" ;;
    single_pybullet|single_mujoco)
      $GG evaluate grasps --backend "${r#single_}" --mode single --scenes "$N" --seed 0 \
        "${three_scorers[@]}" "${three_maps[@]}" --workers "$W" --out "$OUT/$r" ;;
    depth_pybullet|depth_mujoco)
      $GG evaluate grasps --backend "${r#depth_}" --mode single --scenes "$N" --seed 0 \
        --contact-source depth "${three_scorers[@]}" --estimator pix2stiffness \
        --workers "$W" --out "$OUT/$r" ;;
    clutter_pybullet|clutter_mujoco)
      $GG evaluate grasps --backend "${r#clutter_}" --mode clutter --scenes "$E" --bin-items 8 \
        --seed 0 "${three_scorers[@]}" "${three_maps[@]}" --workers "$W" --out "$OUT/$r" ;;
    stability_pybullet|stability_mujoco)  # issue 10: the stiffness_stability scorer vs FGE
      $GG evaluate grasps --backend "${r#stability_}" --mode single --scenes "$N" --seed 0 \
        --scorer fge --scorer stability --estimator pix2stiffness --workers "$W" --out "$OUT/$r" ;;
    stability_clutter_pybullet|stability_clutter_mujoco)
      $GG evaluate grasps --backend "${r#stability_clutter_}" --mode clutter --scenes "$E" \
        --bin-items 8 --seed 0 --scorer fge --scorer stability --estimator pix2stiffness \
        --workers "$W" --out "$OUT/$r" ;;
    stress_pybullet|stress_mujoco)
      .venv/bin/python benchmarks/stress.py --backend "${r#stress_}" --attempts 1000 --seed 0 \
        --out "$OUT/$r" ;;
    *) echo "error: unknown run '$r' (known: ${ALL[*]})" >&2; exit 2 ;;
  esac
  # only now, after every command of the run exited 0 (set -e stops the script otherwise)
  if [ -n "$had" ] && [ "$had" = "$(records "$OUT/$r")" ]; then
    echo "results.sh: $r: nothing left to run (its records are unchanged), so $OUT/$r.commit" \
      "is kept as it was" >&2
  elif [ -n "$commit" ]; then
    { echo "$commit"; [ -z "$before" ] || echo "$before"; } > "$OUT/$r.commit"
  fi
done
