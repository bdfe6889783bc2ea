#!/usr/bin/env bash
# mdreg-dataset --dump-config / --config for every subcommand that has parameters: the dump reads
# back to itself, the command line wins over the file, and an unknown key, a wrong type or an
# out-of-range value is refused naming the file and the key, with nothing written.
set -u
. "$(dirname "$0")/../common/cli_test.sh"
cli_test_init dataset-config
DS=$BIN/mdreg-dataset
MILK=$DATA/kinect/milk_cartoon_all_small_clorox.pcd
hash() { sha256sum "$1" | cut -d' ' -f1; }

# --- round trip: dump, read back, dump again: the same text, for each subcommand
for sub in ingest rotate view synth import-tum; do
  $DS $sub --dump-config >"$TMP/$sub.toml" 2>"$TMP/err" || { fail "$sub --dump-config: $(cat "$TMP/err")"; continue; }
  grep -q "^\[$sub\]$" "$TMP/$sub.toml" || fail "$sub --dump-config has no [$sub] section: $(cat "$TMP/$sub.toml")"
  $DS $sub --config "$TMP/$sub.toml" --dump-config >"$TMP/$sub.again.toml" 2>"$TMP/err" \
    && cmp -s "$TMP/$sub.toml" "$TMP/$sub.again.toml" && pass "$sub: --dump-config reads back to itself" \
    || fail "$sub: round trip differs: $(diff "$TMP/$sub.toml" "$TMP/$sub.again.toml") $(cat "$TMP/err")"
done
# mdreg-eval's layout: [section] and [section.sub] tables, "key = value", reals with a point.
grep -qx "\[ingest.noise\]" "$TMP/ingest.toml" && grep -qx "random_seed = 1" "$TMP/ingest.toml" \
  && grep -qx "synthesize_b = \"none\"" "$TMP/ingest.toml" && grep -qx "rotation_deg = 0.02" "$TMP/ingest.toml" \
  && grep -qx "max_rotation_deg = 60.0" "$TMP/rotate.toml" && grep -qx "rotations = \[\]" "$TMP/rotate.toml" \
  && pass "layout: sections, key = value, reals with a point" || fail "layout: $(cat "$TMP/ingest.toml" "$TMP/rotate.toml")"

# --- flags reach the dump; the file's values come back; the command line wins over the file
$DS ingest --seed 7 --static-tolerance-deg 0.5 --synthesize-b kinect --noise.dropout_random 0.1 --dump-config \
  >"$TMP/mine.toml" 2>&1
grep -qx "random_seed = 7" "$TMP/mine.toml" && grep -qx "rotation_deg = 0.5" "$TMP/mine.toml" \
  && grep -qx "dropout_random = 0.1" "$TMP/mine.toml" && pass "flags and --noise.* fields in the dump" \
  || fail "flags not in the dump: $(cat "$TMP/mine.toml")"
$DS ingest --config "$TMP/mine.toml" --seed 9 --dump-config >"$TMP/won.toml" 2>&1
grep -qx "random_seed = 9" "$TMP/won.toml" && grep -qx "rotation_deg = 0.5" "$TMP/won.toml" \
  && pass "ingest: the command line wins, the rest comes from the file" || fail "CLI-wins: $(cat "$TMP/won.toml")"

# --- a real run from a file: ingest (seed from the file) and rotate (rotations from the file)
CAT=$TMP/c.h5
$DS ingest --catalogue "$CAT" --scene milk --a "$MILK" --config "$TMP/mine.toml" 2>"$TMP/log" \
  || fail "ingest --config: $(cat "$TMP/log")"
seed=$($DS info --catalogue "$CAT" --json | python3 -c 'import json,sys; m=json.load(sys.stdin)["scenes"][0]["meta"]; print(m["noise_model"]["random_seed"], m["config"]["noise"]["dropout_random"], m["config"]["synthesize_b"])')
[ "$seed" = "7 0.1 kinect" ] && pass "ingest --config: B synthesized with the file's seed and noise, config stored" \
  || fail "ingest --config stored '$seed'"
printf '[rotate]\nrotations = [0, 30.0]\n' >"$TMP/rot.toml"
$DS rotate --catalogue "$CAT" --config "$TMP/rot.toml" --quiet 2>"$TMP/log" || fail "rotate --config: $(cat "$TMP/log")"
$DS rotate --catalogue "$CAT" --config "$TMP/rot.toml" --rotations 10 --quiet 2>"$TMP/log" \
  || fail "rotate --config --rotations: $(cat "$TMP/log")"
names=$($DS info --catalogue "$CAT" --json | python3 -c 'import json,sys; print(",".join(s["name"] for s in json.load(sys.stdin)["scenes"][0]["samples"]))')
[ "$names" = "rot_+000.00,rot_+010.00,rot_+030.00" ] && pass "rotate: rotations from the file, then --rotations wins" \
  || fail "rotate samples '$names'"
$DS verify --catalogue "$CAT" --quiet || fail "verify after configured runs"

# --- strict: each bad file is refused naming the file and the key; the catalogue is unchanged
before=$(hash "$CAT")
bad() {  # description, subcommand, file text, fragment...
  local what=$1 sub=$2 text=$3; shift 3
  printf '%b' "$text" >"$TMP/bad.toml"
  local args=(--catalogue "$CAT")
  case $sub in
    ingest) args+=(--scene x --a "$MILK" --synthesize-b kinect) ;;
    view) args+=(--scene milk --yaw 10) ;;
    *) args+=(--scene milk) ;;
  esac
  if $DS $sub "${args[@]}" --config "$TMP/bad.toml" >"$TMP/out" 2>&1; then fail "$what: exit 0"; return; fi
  grep -qF "$TMP/bad.toml" "$TMP/out" || { fail "$what: the message does not name the file: $(cat "$TMP/out")"; return; }
  for frag in "$@"; do
    grep -qF -- "$frag" "$TMP/out" || { fail "$what: the message lacks '$frag': $(cat "$TMP/out")"; return; }
  done
  pass "$what"
}
bad "unknown key" ingest '[ingest]\nintrinsic = "fit"\n' "unknown configuration key 'ingest.intrinsic'"
bad "unknown key in a sub-section" ingest '[ingest.noise]\naxial_z = 1.0\n' "'ingest.noise.axial_z'"
bad "another command's section" rotate '[ingest]\nintrinsics = "fit"\n' "'ingest.intrinsics'"
bad "wrong type: string for a number" rotate '[rotate]\nmax_rotation_deg = "sixty"\n' "rotate.max_rotation_deg" "expected a number"
bad "wrong type: number for a bool" ingest '[ingest]\nrequire_static = 1\n' "ingest.require_static" "true or false"
bad "wrong type: not an array" rotate '[rotate]\nrotations = 30\n' "rotate.rotations" "an array"
bad "an unknown enum name" ingest '[ingest]\nsynthesize_b = "gauss"\n' "ingest.synthesize_b" "none or kinect"
bad "negative seed" ingest '[ingest.noise]\nrandom_seed = -1\n' "ingest.noise.random_seed" "an integer in 0.."
bad "integer out of its type" view '[view]\nrandom = 99999999999\n' "view.random" "an integer in"
bad "out of range: probability 2" ingest '[ingest.noise]\ndropout_random = 2.0\n' "dropout_random" "[0, 1]"
bad "out of range: rotation step" rotate '[rotate]\nrotation_res_deg = 0.001\n' "rotate.rotation_res_deg"
bad "out of range: tolerance" ingest '[ingest.static_tolerance]\nrotation_deg = -1.0\n' "ingest.static_tolerance.rotation_deg"
bad "out of range: rotation" rotate '[rotate]\nrotations = [200.0]\n' "rotate.rotations"
bad "bad intrinsics text" ingest '[ingest]\nintrinsics = "1,2"\n' "ingest.intrinsics"
bad "TOML syntax" rotate '[rotate]\nmax_rotation_deg = = 3\n' "TOML error at line 2"
[ "$(hash "$CAT")" = "$before" ] && pass "refused configurations changed nothing" || fail "a refused run changed the catalogue"
expect_error "a directory as --config" "not a configuration file" $DS rotate --catalogue "$CAT" --config "$TMP"
expect_error "a bad value on the command line names the flag" "--seed" $DS ingest --seed -1 --dump-config

cli_test_finish dataset_config_test
