#!/usr/bin/env bash
# Install ballu-rt on the robot as a systemd service: a system user, a venv with the package, the launch files,
# the unit. Idempotent (run it again after `git pull` to upgrade); --dry-run prints what it would do.
#
#   sudo deploy/install.sh                      # install and enable (starts at boot)
#   sudo deploy/install.sh --start              # ... and (re)start it now
#   deploy/install.sh --dry-run                 # show the steps, change nothing (no root needed)
#
# Options: --prefix DIR (default /opt/ballu-rt), --user NAME (default ballu), --config FILE (launch file the
# service runs, default /etc/ballu-rt/onboard.yaml), --extras LIST (pip extras, default none: the robot needs
# no torch or MuJoCo), --no-enable, --start, --dry-run.
set -euo pipefail

SOURCE="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
PREFIX=/opt/ballu-rt
USER_NAME=ballu
CONFIG=/etc/ballu-rt/onboard.yaml
EXTRAS=""
ENABLE=1
START=0
DRY=0
ETC=/etc/ballu-rt
UNIT_DIR=/etc/systemd/system
STATE_DIR=/var/lib/ballu-rt
PYTHON="${PYTHON:-python3}"

usage() { sed -n '2,12p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//'; }

while [ $# -gt 0 ]; do
  case "$1" in
    --prefix) PREFIX="$2"; shift 2 ;;
    --user) USER_NAME="$2"; shift 2 ;;
    --config) CONFIG="$2"; shift 2 ;;
    --extras) EXTRAS="$2"; shift 2 ;;
    --no-enable) ENABLE=0; shift ;;
    --start) START=1; shift ;;
    --dry-run) DRY=1; shift ;;
    -h|--help) usage; exit 0 ;;
    *) echo "install.sh: unknown option: $1 (see --help)" >&2; exit 2 ;;
  esac
done

VENV="$PREFIX/venv"

# run CMD...: execute, or in --dry-run print it.
run() {
  if [ "$DRY" = 1 ]; then
    printf '[dry-run]'; printf ' %q' "$@"; printf '\n'
  else
    "$@"
  fi
}
say() { echo "install.sh: $*"; }

if [ "$DRY" = 0 ] && [ "$(id -u)" != 0 ]; then
  echo "install.sh: must run as root (or use --dry-run)" >&2
  exit 1
fi

# 1. The system user: system users are exempt from logind's RemoveIPC (see the unit's comments).
if id -u "$USER_NAME" >/dev/null 2>&1; then
  say "user $USER_NAME exists"
else
  say "creating system user $USER_NAME"
  run useradd --system --user-group --home-dir "$STATE_DIR" --no-create-home --shell /usr/sbin/nologin \
    "$USER_NAME"
fi
for group in i2c gpio; do
  if getent group "$group" >/dev/null 2>&1 && ! id -nG "$USER_NAME" 2>/dev/null | tr ' ' '\n' | grep -qx "$group"
  then
    say "adding $USER_NAME to group $group"
    run usermod -aG "$group" "$USER_NAME"
  fi
done

# 2. The venv and the package (core only by default: numpy, pyyaml, smbus2 and the C++ bus).
if [ -x "$VENV/bin/python" ]; then
  say "venv $VENV exists"
else
  say "creating venv $VENV"
  run mkdir -p "$PREFIX"
  run "$PYTHON" -m venv "$VENV"
fi
spec="$SOURCE"
[ -n "$EXTRAS" ] && spec="$SOURCE[$EXTRAS]"
say "installing ballu-rt from $spec"
run "$VENV/bin/pip" install --quiet --upgrade "$spec"

# 3. Launch files and robot files: copied once; a locally edited file is kept, the shipped one goes next to it.
run mkdir -p "$ETC"
for f in "$SOURCE"/config/*.yaml "$SOURCE"/config/robots/*; do
  [ -f "$f" ] || continue
  rel="${f#"$SOURCE"/config/}"
  dest="$ETC/$rel"
  if [ ! -e "$dest" ]; then
    run install -D -m 0644 "$f" "$dest"
  elif ! cmp -s "$f" "$dest"; then
    say "$dest was edited: keeping it, the shipped version is $dest.new"
    run install -D -m 0644 "$f" "$dest.new"
  fi
done
if [ ! -e /etc/default/ballu-rt ]; then
  say "writing /etc/default/ballu-rt (BALLU_CONFIG=$CONFIG)"
  if [ "$DRY" = 1 ]; then
    echo "[dry-run] echo BALLU_CONFIG=$CONFIG > /etc/default/ballu-rt"
  else
    printf '# Launch file run by ballu-rt.service\nBALLU_CONFIG=%s\n' "$CONFIG" > /etc/default/ballu-rt
  fi
fi

# 4. The unit, rendered from the template.
unit="$(sed -e "s|@VENV@|$VENV|g" -e "s|@USER@|$USER_NAME|g" -e "s|@STATE_DIR@|$STATE_DIR|g" \
  "$SOURCE/deploy/ballu-rt.service.in")"
if [ -f "$UNIT_DIR/ballu-rt.service" ] && [ "$unit" = "$(cat "$UNIT_DIR/ballu-rt.service")" ]; then
  say "unit $UNIT_DIR/ballu-rt.service is up to date"
else
  say "writing $UNIT_DIR/ballu-rt.service"
  if [ "$DRY" = 1 ]; then
    echo "[dry-run] write $UNIT_DIR/ballu-rt.service:"
    printf '%s\n' "$unit" | sed 's/^/[dry-run]   /'
  else
    printf '%s\n' "$unit" > "$UNIT_DIR/ballu-rt.service"
  fi
  run systemctl daemon-reload
fi

# 5. Enable (start at boot) and optionally start now.
if [ "$ENABLE" = 1 ]; then
  run systemctl enable ballu-rt.service
fi
if [ "$START" = 1 ]; then
  run systemctl restart ballu-rt.service
fi
say "done$( [ "$DRY" = 1 ] && echo ' (dry run: nothing was changed)')"
