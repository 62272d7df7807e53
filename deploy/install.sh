#!/usr/bin/env bash
# Install ballu-rt on the robot as a systemd service. Run it again after `git pull` to upgrade.
set -euo pipefail

usage() {
  cat <<'EOF'
Usage: sudo deploy/install.sh [OPTIONS]

Install ballu-rt on the robot as a systemd service: the `ballu` system user, a venv with the package
(/opt/ballu-rt/venv), the launch and robot files (/etc/ballu-rt), the launch file to run
(/etc/default/ballu-rt), the unit (/etc/systemd/system/ballu-rt.service) and `ballu-rt` on PATH
(/usr/local/bin/ballu-rt). Idempotent: run it again after `git pull` to upgrade; a launch or robot file
edited in /etc/ballu-rt is kept (the shipped version goes next to it as FILE.new).

  sudo deploy/install.sh                       install and enable (starts at boot)
  sudo deploy/install.sh --start               ... and (re)start it now
  sudo deploy/install.sh --operator alice      ... and let alice use `ballu-rt status/stop/logs`
  sudo deploy/install.sh --keygen              ... and make the sync link's key /etc/ballu-rt/sync.key
  deploy/install.sh --dry-run                  show the steps, change nothing (no root needed)
  deploy/install.sh --root /tmp/r              install into /tmp/r as if it were / (no root needed)

Options:
  --config FILE    launch file the service runs (BALLU_CONFIG in /etc/default/ballu-rt): a path or a name
                   in /etc/ballu-rt; default /etc/ballu-rt/onboard.yaml. Given, it replaces the one an
                   earlier install wrote; not given, an existing /etc/default/ballu-rt is kept.
  --user NAME      system user (and group) the service runs as (default ballu)
  --operator NAME  add user NAME to that group: the service's control socket, run folders and bus are
                   open to the group (repeatable)
  --prefix DIR     where the venv goes (default /opt/ballu-rt: DIR/venv)
  --venv DIR       run the service from this existing environment (one with ballu-rt installed, e.g. a venv
                   you manage) instead of creating and upgrading PREFIX/venv
  --python PY      interpreter the venv is made with (default $PYTHON, else python3)
  --system-site-packages
                   the venv also sees PY's packages (e.g. Debian's python3-numpy: no build on the Pi)
  --extras LIST    pip extras (default none: the robot needs no torch or MuJoCo)
  --root DIR       install into DIR as if it were /: every file under DIR, and the commands that would change
                   this machine (useradd, usermod, systemctl) are printed, not run. For tests and for
                   inspecting an install (a venv is not relocatable: DIR/opt/ballu-rt/venv runs from DIR)
  --keygen         make the sync link's pre-shared key /etc/ballu-rt/sync.key (mode 0600, owned by --user)
                   when there is none; copy it to each workstation as ~/.config/ballu-rt/sync.key
  --agent-listen ADDR
                   where the agent's ballu-syncd listens for workstations (default 0.0.0.0:7448)
  --no-agent       do not install ballu-rt-agent.service (no `ballu-rt ... --host` from workstations)
  --no-enable      do not enable the units (they do not start at boot)
  --start          (re)start the service now
  --dry-run        print every step and change nothing
  -h, --help       this help
EOF
}

SOURCE="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
PREFIX=/opt/ballu-rt
VENV=""
USER_NAME=ballu
OPERATORS=()
CONFIG=/etc/ballu-rt/onboard.yaml
CONFIG_GIVEN=0
EXTRAS=""
PYTHON="${PYTHON:-python3}"
SITE_PACKAGES=0
ROOT=""
ENABLE=1
START=0
DRY=0
KEYGEN=0
AGENT=1
AGENT_LISTEN=0.0.0.0:7448
# Fixed paths of the installed system. ETC is ballu_rt.config.paths.SYSTEM_CONFIG_DIR (the CLI searches it
# too); the unit's RuntimeDirectory=ballu-rt is ballu_rt.supervisor.paths.SERVICE_RUNTIME_DIR.
ETC=/etc/ballu-rt
DEFAULTS=/etc/default/ballu-rt
UNIT_DIR=/etc/systemd/system
STATE_DIR=/var/lib/ballu-rt
BIN_LINK=/usr/local/bin/ballu-rt

die() { echo "install.sh: $*" >&2; exit "${EXIT:-1}"; }
say() { echo "install.sh: $*"; }
need() { [ $# -ge 2 ] && [ -n "$2" ] || EXIT=2 die "$1 needs a value (see --help)"; }

while [ $# -gt 0 ]; do
  case "$1" in
    --prefix) need "$@"; PREFIX="$2"; shift 2 ;;
    --venv) need "$@"; VENV="$2"; shift 2 ;;
    --user) need "$@"; USER_NAME="$2"; shift 2 ;;
    --operator) need "$@"; OPERATORS+=("$2"); shift 2 ;;
    --config) need "$@"; CONFIG="$2"; CONFIG_GIVEN=1; shift 2 ;;
    --extras) need "$@"; EXTRAS="$2"; shift 2 ;;
    --python) need "$@"; PYTHON="$2"; shift 2 ;;
    --system-site-packages) SITE_PACKAGES=1; shift ;;
    --root) need "$@"; ROOT="$2"; shift 2 ;;
    --no-enable) ENABLE=0; shift ;;
    --keygen) KEYGEN=1; shift ;;
    --no-agent) AGENT=0; shift ;;
    --agent-listen) need "$@"; AGENT_LISTEN="$2"; shift 2 ;;
    --start) START=1; shift ;;
    --dry-run) DRY=1; shift ;;
    -h|--help) usage; exit 0 ;;
    *) EXIT=2 die "unknown option: $1 (see --help)" ;;
  esac
done

# Every path that goes into the unit is absolute; --root is made absolute (the files are written under it).
for pair in "--prefix:$PREFIX" "--venv:$VENV"; do
  value="${pair#*:}"
  [ -z "$value" ] || [ "${value#/}" != "$value" ] || EXIT=2 die "${pair%%:*} must be an absolute path: $value"
done
case "$CONFIG" in
  /*) ;;
  */*) EXIT=2 die "--config must be an absolute path or a name in $ETC (e.g. onboard): $CONFIG" ;;
  *) ;;
esac
[[ "$USER_NAME" =~ ^[a-z_][a-z0-9_-]*$ ]] || EXIT=2 die "--user: not a valid user name: $USER_NAME"
if [ -n "$ROOT" ]; then
  mkdir -p "$ROOT" 2>/dev/null || [ "$DRY" = 1 ] || die "--root: cannot create $ROOT"
  if [ -d "$ROOT" ]; then ROOT="$(cd "$ROOT" && pwd)"; else ROOT="$(realpath -m "$ROOT")"; fi
  [ "$ROOT" != / ] || ROOT=""
fi
VENV_GIVEN=0
if [ -n "$VENV" ]; then VENV_GIVEN=1; else VENV="$PREFIX/venv"; fi

# run CMD...: execute, or in --dry-run print it.
run() {
  if [ "$DRY" = 1 ]; then
    printf '[dry-run]'; printf ' %q' "$@"; printf '\n'
  else
    "$@"
  fi
}
# system CMD...: a command that changes this machine beyond the files (users, systemd): with --root printed,
# not run.
system() {
  if [ -n "$ROOT" ]; then
    printf '[root %s: not run]' "$ROOT"; printf ' %q' "$@"; printf '\n'
  else
    run "$@"
  fi
}
# write FILE: stdin into ROOT/FILE (or, in --dry-run, shown).
write() {
  if [ "$DRY" = 1 ]; then
    echo "[dry-run] write $ROOT$1:"
    sed 's/^/[dry-run]   /'
  else
    mkdir -p "$(dirname "$ROOT$1")"
    cat > "$ROOT$1.tmp.$$"
    mv -f "$ROOT$1.tmp.$$" "$ROOT$1"
  fi
}
group_exists() {
  if [ -n "$ROOT" ]; then grep -q "^$1:" "$ROOT/etc/group" 2>/dev/null; else getent group "$1" >/dev/null 2>&1; fi
}
in_group() { id -nG "$1" 2>/dev/null | tr ' ' '\n' | grep -qx "$2"; }

if [ "$DRY" = 0 ] && [ -z "$ROOT" ] && [ "$(id -u)" != 0 ]; then
  die "must run as root (or use --dry-run, or --root DIR)"
fi

# 1. The system user: system users are exempt from logind's RemoveIPC (see the unit's comments). The devices'
# groups that exist on this machine: the user joins them and the unit names them (SupplementaryGroups=).
GROUPS_FOUND=()
for group in i2c gpio; do
  if group_exists "$group"; then GROUPS_FOUND+=("$group"); fi
done
if [ -z "$ROOT" ] && id -u "$USER_NAME" >/dev/null 2>&1; then
  say "user $USER_NAME exists"
else
  say "creating system user $USER_NAME"
  system useradd --system --user-group --home-dir "$STATE_DIR" --no-create-home --shell /usr/sbin/nologin \
    "$USER_NAME"
fi
for group in "${GROUPS_FOUND[@]}"; do
  if [ -n "$ROOT" ] || ! in_group "$USER_NAME" "$group"; then
    say "adding $USER_NAME to group $group"
    system usermod -aG "$group" "$USER_NAME"
  fi
done
for op in "${OPERATORS[@]}"; do
  [ -n "$ROOT" ] || id -u "$op" >/dev/null 2>&1 || die "--operator: no such user: $op"
  if [ -n "$ROOT" ] || ! in_group "$op" "$USER_NAME"; then
    say "adding operator $op to group $USER_NAME (takes effect at their next login)"
    system usermod -aG "$USER_NAME" "$op"
  fi
done

# 2. The venv and the package (core only by default: numpy, pyyaml, smbus2, tqdm and the C++ bus).
if [ "$VENV_GIVEN" = 1 ]; then
  [ -x "$ROOT$VENV/bin/ballu-rt" ] || [ "$DRY" = 1 ] || die "--venv: $ROOT$VENV/bin/ballu-rt does not exist"
  say "using the environment $VENV as it is (not upgraded)"
else
  if [ -x "$ROOT$VENV/bin/python" ]; then
    say "venv $ROOT$VENV exists"
  else
    say "creating venv $ROOT$VENV"
    venv_args=()
    [ "$SITE_PACKAGES" = 0 ] || venv_args+=(--system-site-packages)
    run mkdir -p "$ROOT$PREFIX"
    run "$PYTHON" -m venv "${venv_args[@]}" "$ROOT$VENV"
  fi
  spec="$SOURCE"
  [ -n "$EXTRAS" ] && spec="${SOURCE}[$EXTRAS]"
  say "installing ballu-rt from $spec"
  run "$ROOT$VENV/bin/pip" install --quiet --upgrade "$spec"
fi

# 3. Launch files and robot files: copied once; a locally edited file is kept, the shipped one goes next to it.
run mkdir -p "$ROOT$ETC"
for f in "$SOURCE"/config/*.yaml "$SOURCE"/config/robots/*; do
  [ -f "$f" ] || continue
  rel="${f#"$SOURCE"/config/}"
  dest="$ROOT$ETC/$rel"
  if [ ! -e "$dest" ]; then
    run install -D -m 0644 "$f" "$dest"
  elif ! cmp -s "$f" "$dest"; then
    say "$dest was edited: keeping it, the shipped version is $dest.new"
    run install -D -m 0644 "$f" "$dest.new"
  fi
done

# The launch file to run: --config replaces what an earlier install wrote; without it an existing file is kept.
defaults_text() { printf '# Launch file run by ballu-rt.service (deploy/install.sh --config FILE changes it)\nBALLU_CONFIG=%s\n' "$1"; }
if [ ! -e "$ROOT$DEFAULTS" ]; then
  say "writing $ROOT$DEFAULTS (BALLU_CONFIG=$CONFIG)"
  defaults_text "$CONFIG" | write "$DEFAULTS"
elif [ "$CONFIG_GIVEN" = 1 ]; then
  current="$(sed -n 's/^BALLU_CONFIG=//p' "$ROOT$DEFAULTS" | tail -n 1)"
  if [ "$current" = "$CONFIG" ]; then
    say "$ROOT$DEFAULTS already runs $CONFIG"
  else
    say "$ROOT$DEFAULTS: BALLU_CONFIG=$CONFIG (was ${current:-unset})"
    { grep -v '^BALLU_CONFIG=' "$ROOT$DEFAULTS" || true; echo "BALLU_CONFIG=$CONFIG"; } | write "$DEFAULTS"
  fi
else
  CONFIG="$(sed -n 's/^BALLU_CONFIG=//p' "$ROOT$DEFAULTS" | tail -n 1)"
  CONFIG="${CONFIG:-/etc/ballu-rt/onboard.yaml}"
  say "keeping $ROOT$DEFAULTS (BALLU_CONFIG=$CONFIG; --config FILE changes it)"
fi

# The launch file must load with the installed ballu-rt and the service's configuration folder, before the
# unit is enabled or restarted on it.
check_config="$CONFIG"
[ "${CONFIG#/}" = "$CONFIG" ] || check_config="$ROOT$CONFIG"
if [ "$DRY" = 1 ]; then
  echo "[dry-run] BALLU_CONFIG_DIR=$ROOT$ETC $ROOT$VENV/bin/ballu-rt up --check $check_config"
elif ! out="$(BALLU_CONFIG_DIR="$ROOT$ETC" "$ROOT$VENV/bin/ballu-rt" up --check "$check_config" 2>&1)"; then
  printf '%s\n' "$out" >&2
  die "the launch file $CONFIG does not pass \`ballu-rt up --check\`: the unit was not changed"
else
  say "$(printf '%s\n' "$out" | tail -n 1)"
fi

# The sync link's key: made once (never replaced: every workstation holds a copy), owned by the service's user
# (the daemon refuses a key file that is not its own, or that others can read).
KEY_FILE="$ETC/sync.key"
if [ "$KEYGEN" = 1 ]; then
  if [ -e "$ROOT$KEY_FILE" ]; then
    say "keeping the sync key $ROOT$KEY_FILE (copy it to workstations as ~/.config/ballu-rt/sync.key)"
  else
    say "making the sync key $ROOT$KEY_FILE (mode 0600)"
    run "$ROOT$VENV/bin/ballu-rt" sync keygen --out "$ROOT$KEY_FILE" -q
  fi
  system chown "$USER_NAME:$USER_NAME" "$KEY_FILE"
elif [ ! -e "$ROOT$KEY_FILE" ]; then
  say "no sync key $ROOT$KEY_FILE: the sync link and the agent refuse to run without one (--keygen makes it)"
fi

# 4. `ballu-rt` on PATH for operators: a link to the venv's (relative, so that it is right under --root too).
link_target="../../..$VENV/bin/ballu-rt"
if [ -L "$ROOT$BIN_LINK" ] && [ "$(readlink "$ROOT$BIN_LINK")" = "$link_target" ]; then
  say "$ROOT$BIN_LINK is up to date"
elif [ -e "$ROOT$BIN_LINK" ] && [ ! -L "$ROOT$BIN_LINK" ]; then
  say "warning: $ROOT$BIN_LINK exists and is not a link: left alone (the service's is $VENV/bin/ballu-rt)"
else
  say "linking $ROOT$BIN_LINK -> $link_target"
  run mkdir -p "$(dirname "$ROOT$BIN_LINK")"
  run ln -sfn "$link_target" "$ROOT$BIN_LINK"
fi

# 5. The units, rendered from the one template: the supervisor and (unless --no-agent) the agent.
protect_home=yes
for p in "$VENV" "$ETC"; do
  case "$p" in /home/*|/root/*|/run/user/*) protect_home=read-only ;; esac
done
render_unit() {  # render_unit DESCRIPTION EXEC_START
  sed -e "s|@DESCRIPTION@|$1|g" -e "s|@EXEC_START@|$2|g" -e "s|@VENV@|$VENV|g" -e "s|@USER@|$USER_NAME|g" \
    -e "s|@STATE_DIR@|$STATE_DIR|g" -e "s|@ETC@|$ETC|g" -e "s|@CONFIG@|$CONFIG|g" \
    -e "s|@GROUPS@|${GROUPS_FOUND[*]:-}|g" -e "s|@PROTECT_HOME@|$protect_home|g" "$SOURCE/deploy/ballu-rt.service.in"
}
install_unit() {  # install_unit NAME TEXT
  local unit_file="$UNIT_DIR/$1"
  if [ -f "$ROOT$unit_file" ] && [ "$2" = "$(cat "$ROOT$unit_file")" ]; then
    say "unit $ROOT$unit_file is up to date"
  else
    say "writing $ROOT$unit_file"
    printf '%s\n' "$2" | write "$unit_file"
    RELOAD=1
  fi
}
RELOAD=0
UNITS=(ballu-rt.service)
install_unit ballu-rt.service "$(render_unit "ballu-rt supervisor: the shared-memory bus and every process of the robot" \
  "$VENV/bin/ballu-rt up \${BALLU_CONFIG}")"
if [ "$AGENT" = 1 ]; then
  install_unit ballu-rt-agent.service "$(render_unit "ballu-rt agent: launch files started, watched and stopped from workstations (ballu-rt ... --host)" \
    "$VENV/bin/ballu-rt agent --listen $AGENT_LISTEN --key $KEY_FILE")"
  UNITS+=(ballu-rt-agent.service)
fi
[ "$RELOAD" = 0 ] || system systemctl daemon-reload

# 6. Enable (start at boot) and optionally start now.
if [ "$ENABLE" = 1 ]; then
  system systemctl enable "${UNITS[@]}"
fi
if [ "$START" = 1 ]; then
  system systemctl restart "${UNITS[@]}"
fi
if [ "${#OPERATORS[@]}" = 0 ]; then
  say "operators: \`sudo usermod -aG $USER_NAME NAME\` (or --operator NAME) lets NAME use ballu-rt status/stop/logs"
fi
say "done$( [ "$DRY" = 1 ] && echo ' (dry run: nothing was changed)')$( [ -n "$ROOT" ] && echo " (into $ROOT)")"
