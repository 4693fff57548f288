#!/usr/bin/env bash
# Checks the systemd unit (config/inflink.service) and the udev rules (udev/99-inflink.rules).
#
# Usage: tools/ci/verify-units.sh [INFLINK_BINARY]
#
# The unit: `systemd-analyze verify` refuses a unit whose ExecStart binary does not exist, and
# /usr/local/bin/inflink is not installed here. So a copy of the unit, identical except that
# ExecStart names the freshly built binary (built if missing), is verified. Any line systemd
# prints about the unit fails the check, not only a non-zero exit. `systemd-analyze security`
# then rates the sandboxing offline and fails if its exposure rises above 2.0 (now 1.4).
#
# The rules: `udevadm verify` (systemd 254 and later) when it exists; always, a checker here that
# fails on malformed lines, a match written as an assignment (or the reverse), a GOTO without
# its LABEL, any MODE that gives others access (0666, 0664, ...), a MODE without
# GROUP="inflink", and a camera of KNOWN_CAMERAS (src/source/spec.rs) missing from either the
# usb_device or the video4linux section. The checker is run on a bad copy too, to show that it
# fails.
set -euo pipefail
cd "$(dirname "$0")/../.."

unit=config/inflink.service
rules=udev/99-inflink.rules
spec=src/source/spec.rs
installed_exec=/usr/local/bin/inflink
max_exposure=20 # systemd-analyze's scale: 20 = 2.0

tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
fail() {
  echo "verify-units: $*" >&2
  exit 1
}

# --- the unit ---------------------------------------------------------------------------------
command -v systemd-analyze >/dev/null 2>&1 || fail "no systemd-analyze (Debian package systemd)"
bin=${1:-${CARGO_TARGET_DIR:-target}/debug/inflink}
if [[ ! -x $bin ]]; then
  cargo build --bin inflink
fi
[[ -x $bin ]] || fail "no inflink binary at $bin"
bin=$(realpath "$bin")

grep -q "^ExecStart=$installed_exec " "$unit" ||
  fail "$unit: ExecStart does not start with $installed_exec"
sed "s|^ExecStart=$installed_exec |ExecStart=$bin |" "$unit" >"$tmp/inflink.service"
if ! grep -q "^ExecStart=$bin " "$tmp/inflink.service"; then
  fail "could not point the copy of $unit at $bin"
fi

set +e
out=$(systemd-analyze verify --man=no "$tmp/inflink.service" 2>&1)
rc=$?
set -e
about=$(grep -E "inflink|$tmp" <<<"$out" || true)
if ((rc != 0)) || [[ -n $about ]]; then
  printf '%s\n' "$out" >&2
  fail "systemd-analyze verify: $unit has problems (exit $rc)"
fi
echo "verify-units: $unit: systemd-analyze verify is clean"

set +e
security=$(systemd-analyze security --offline=yes --threshold="$max_exposure" \
  "$tmp/inflink.service" 2>&1)
rc=$?
set -e
echo "verify-units: $unit: $(grep 'Overall exposure' <<<"$security" || echo "no exposure rating")"
if ((rc != 0)); then
  printf '%s\n' "$security" >&2
  fail "systemd-analyze security: $unit exposure above $((max_exposure / 10)).$((max_exposure % 10)) (exit $rc)"
fi

# --- the rules --------------------------------------------------------------------------------
if command -v udevadm >/dev/null 2>&1 && udevadm verify --help >/dev/null 2>&1; then
  udevadm verify "$rules"
  echo "verify-units: $rules: udevadm verify is clean"
else
  echo "verify-units: $rules: no \`udevadm verify\` here (systemd < 254), using the checker only"
fi

# The USB ids of KNOWN_CAMERAS, as "vvvv:pppp" lines.
known=$(awk '/^pub const KNOWN_CAMERAS/ { on = 1 } on && /^\];/ { on = 0 }
  on && match($0, /\(0x[0-9a-fA-F]+, 0x[0-9a-fA-F]+,/) {
    split(substr($0, RSTART + 1, RLENGTH - 2), id, ", ")
    printf "%s:%s\n", tolower(substr(id[1], 3)), tolower(substr(id[2], 3))
  }' "$spec")
[[ -n $known ]] || fail "found no KNOWN_CAMERAS in $spec"

check_rules() { # file
  awk -v known="$known" '
    function bad(msg) { printf "%s:%d: %s\n", FILENAME, FNR, msg; errors++ }
    BEGIN {
      split(known, ids, "\n")
      # Keys that only match, keys that only assign, and keys that do either.
      n = split("ACTION DEVPATH KERNEL KERNELS SUBSYSTEM SUBSYSTEMS DRIVER DRIVERS ATTRS TAGS TEST PROGRAM RESULT", a, " ")
      for (i = 1; i <= n; i++) kind[a[i]] = "match"
      n = split("MODE GROUP OWNER RUN GOTO LABEL IMPORT OPTIONS SECLABEL", a, " ")
      for (i = 1; i <= n; i++) kind[a[i]] = "assign"
      n = split("ATTR ENV TAG SYMLINK NAME SYSCTL CONST", a, " ")
      for (i = 1; i <= n; i++) kind[a[i]] = "either"
    }
    /^[ \t]*(#|$)/ { next }
    {
      line = $0
      sub(/^[ \t]+/, "", line); sub(/[ \t]+$/, "", line)
      mode = ""; group = ""; sub_ = ""; devtype = ""; vid = ""; pid = ""; op_vid = ""
      while (line != "") {
        if (!match(line, /^[A-Z_]+(\{[^}"]*\})?(==|!=|\+=|-=|:=|=)"[^"]*"/)) {
          bad("cannot parse \"" line "\""); next
        }
        tok = substr(line, 1, RLENGTH); line = substr(line, RLENGTH + 1)
        match(tok, /^[A-Z_]+/); key = substr(tok, 1, RLENGTH)
        attr = ""
        if (match(tok, /\{[^}]*\}/)) attr = substr(tok, RSTART + 1, RLENGTH - 2)
        match(tok, /(==|!=|\+=|-=|:=|=)"/); op = substr(tok, RSTART, RLENGTH - 1)
        value = substr(tok, RSTART + RLENGTH); sub(/"$/, "", value)
        if (!(key in kind)) bad("unknown key " key)
        else if (kind[key] == "match" && op != "==" && op != "!=") bad(key " must be matched (== or !=), not assigned with " op)
        else if (kind[key] == "assign" && (op == "==" || op == "!=")) bad(key " is assigned, not matched with " op)
        if (key == "GOTO") gotos[value] = FNR
        if (key == "LABEL") labels[value] = 1
        if (key == "MODE") mode = value
        if (key == "GROUP") group = value
        if (key == "SUBSYSTEM" && op == "==") sub_ = value
        if (key == "ENV" && attr == "DEVTYPE" && op == "==") devtype = value
        if ((key == "ATTR" || key == "ATTRS") && attr == "idVendor" && op == "==") vid = value
        if ((key == "ATTR" || key == "ATTRS") && attr == "idProduct" && op == "==") pid = value
        if (line == "") break
        if (!match(line, /^,[ \t]*/)) { bad("expected \", \" before \"" line "\""); next }
        line = substr(line, RLENGTH + 1)
        if (line == "") bad("trailing comma")
      }
      if (mode != "") {
        if (mode !~ /^0?[0-7][0-7][0-7]$/) bad("MODE=\"" mode "\" is not an octal mode")
        else if (substr(mode, length(mode), 1) != "0") bad("MODE=\"" mode "\" gives every user access; use 0660 and GROUP=\"inflink\"")
        if (group != "inflink") bad("MODE without GROUP=\"inflink\"")
      }
      if (vid != "" && mode != "") {
        if (sub_ == "usb" && devtype == "usb_device") usb[vid ":" pid] = 1
        else if (sub_ == "video4linux") v4l[vid ":" pid] = 1
      }
    }
    END {
      for (g in gotos) if (!(g in labels)) { printf "%s:%d: GOTO=\"%s\" has no LABEL\n", FILENAME, gotos[g], g; errors++ }
      for (i in ids) {
        if (ids[i] == "") continue
        if (!(ids[i] in usb)) { printf "%s: no usb_device line for %s (KNOWN_CAMERAS)\n", FILENAME, ids[i]; errors++ }
        if (!(ids[i] in v4l)) { printf "%s: no video4linux line for %s (KNOWN_CAMERAS)\n", FILENAME, ids[i]; errors++ }
      }
      exit (errors > 0 ? 1 : 0)
    }' "$1"
}

check_rules "$rules" >&2 || fail "$rules: the checker found problems (above)"
echo "verify-units: $rules: the checker is clean ($(wc -l <<<"$known") known cameras, each in both sections)"

# The checker must catch what it is for: a world-accessible mode and a match typed as "=".
awk '!/^#/ && !m && sub(/MODE="0660"/, "MODE=\"0666\"") { m = 1 }
  !/^#/ && !s && sub(/SUBSYSTEM=="video4linux"/, "SUBSYSTEM=\"video4linux\"") { s = 1 }
  { print }' "$rules" >"$tmp/bad.rules"
if check_rules "$tmp/bad.rules" >"$tmp/bad.out" 2>&1; then
  fail "the rules checker passed a copy with MODE=\"0666\" and SUBSYSTEM=\"video4linux\""
fi
grep -q 'MODE="0666" gives every user access' "$tmp/bad.out" || fail "checker missed MODE=0666"
grep -q 'SUBSYSTEM must be matched' "$tmp/bad.out" || fail "checker missed SUBSYSTEM="
echo "verify-units: the rules checker rejects MODE=\"0666\" and a match written as an assignment"
