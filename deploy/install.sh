#!/usr/bin/env bash
# Install (or remove) the uav-search companion on a Debian-like board: Raspberry Pi OS, Ubuntu on a
# Jetson, any aarch64 or x86_64 Debian/Ubuntu with systemd and Python >= 3.11. See docs/DEPLOY.md.
#
#   sudo deploy/install.sh --uav 0                 # from this checkout; flies /etc/uav-search/uav0.toml
#   sudo deploy/install.sh --wheel dist/uav_search-0.1.0-py3-none-any.whl --uav 1
#   sudo deploy/install.sh --uninstall [--purge]
#   deploy/install.sh --root /tmp/tree --uav 0      # stage into a folder as if it were /
#
# What it installs (paths under --root DIR when given):
#   /opt/uav-search/venv                  virtual environment with the package (companion, sitl-harness)
#   /opt/uav-search/hil/                  hardware-in-the-loop checks (deploy/hil/*.py)
#   /opt/uav-search/docs/DEPLOY.md
#   /etc/uav-search/uav<N>.toml           from deploy/config/board.toml (uav.index = N); never overwritten
#   /etc/uav-search/scenario.toml         the map, scenario one as a placeholder; never overwritten
#   /var/lib/uav-search/logs              flight logs (the unit's StateDirectory)
#   /var/cache/uav-search                 numba's compiled planner (the unit's CacheDirectory)
#   /etc/systemd/system/uav-companion@.service, enabled as uav-companion@<N> with --uav N
# and the system user uav-search (in the groups dialout and video). Running it again gives the same result (the package is reinstalled,
# configuration files are kept). --uninstall removes the venv, the HIL scripts and the unit, and keeps
# /etc/uav-search (configuration, mesh key), /var/lib/uav-search (flight logs), the cache and the user;
# --purge removes those as well.
#
# With --root DIR nothing outside DIR changes: no user is created and no file is chowned (both printed
# as skipped), and the unit is enabled with `systemctl --root=DIR`, which only makes the symlink in DIR.
# A venv is not relocatable: the one under DIR runs from DIR only.
set -euo pipefail

readonly APP=uav-search
readonly UNIT_TEMPLATE=uav-companion@.service
readonly SCRIPT_DIR="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
readonly CHECKOUT="$(dirname "$SCRIPT_DIR")"

ROOT=/
DRY_RUN=0
UNINSTALL=0
PURGE=0
WHEEL=""
SOURCE="$CHECKOUT"
UAV=""
PYTHON=python3
PIP_ARGS=""

usage() {
    cat <<EOF
usage: $(basename "$0") [options]

  --uav N           the UAV this board flies: write /etc/$APP/uav<N>.toml (kept if present) and enable
                    uav-companion@<N> (started at every boot: it arms and takes off once the autopilot
                    is armable)
  --wheel FILE      install the package from this wheel
  --source DIR      install the package from this checkout (default: $CHECKOUT)
  --python PY       interpreter for the venv, Python >= 3.11 (default: python3)
  --pip-args ARGS   extra pip arguments, e.g. "--no-index --find-links /media/usb/wheels" offline
  --root DIR        install into DIR as if it were / (no user, no chown, no running systemd)
  --dry-run         print what would be done, change nothing
  --uninstall       remove what was installed; keep /etc/$APP, /var/lib/$APP and the user
  --purge           with --uninstall: remove those too
  -h, --help        this text

exit status: 0 done, 1 failed, 2 bad options (nothing changed)
EOF
}

die() {
    echo "install.sh: $*" >&2
    exit 1
}

# bad_option MESSAGE: a bad command line (exit 2, nothing changed)
bad_option() {
    echo "install.sh: $*" >&2
    exit 2
}

while (($#)); do
    case "$1" in
        --root) ROOT="${2:?--root needs a folder}"; shift 2 ;;
        --dry-run) DRY_RUN=1; shift ;;
        --uninstall) UNINSTALL=1; shift ;;
        --purge) PURGE=1; shift ;;
        --wheel) WHEEL="${2:?--wheel needs a file}"; shift 2 ;;
        --source) SOURCE="${2:?--source needs a folder}"; shift 2 ;;
        --uav) UAV="${2:?--uav needs a number}"; shift 2 ;;
        --python) PYTHON="${2:?--python needs an interpreter}"; shift 2 ;;
        --pip-args) PIP_ARGS="${2?--pip-args needs a value}"; shift 2 ;;
        -h | --help) usage; exit 0 ;;
        *) usage >&2; bad_option "unknown option $1" ;;
    esac
done

# decimal digits without a leading zero: bash would read 010 as octal 8, and TOML refuses index = 010
[[ -z "$UAV" || "$UAV" =~ ^(0|[1-9][0-9]{0,2})$ && "$UAV" -le 254 ]] ||
    bad_option "--uav must be 0 .. 254 in decimal without leading zeros, got $UAV"
((PURGE == 0 || UNINSTALL == 1)) || bad_option "--purge goes with --uninstall"
existing="$ROOT"  # the folder DIR is, or the one it would be made in
while [[ ! -e "$existing" ]]; do existing="$(dirname "$existing")"; done
[[ -d "$existing" ]] || bad_option "--root $ROOT: $existing is not a folder"
if [[ "$ROOT" != / ]]; then
    ((DRY_RUN)) || mkdir -p "$ROOT" || die "cannot create --root $ROOT"
    [[ "$ROOT" == /* ]] || ROOT="$PWD/$ROOT"
    ROOT="${ROOT%/}"
fi
REAL=0
[[ "$ROOT" == / ]] && REAL=1
R="${ROOT%/}"  # prefix of every installed path ("" for a real install)

readonly OPT="$R/opt/$APP" ETC="$R/etc/$APP" STATE="$R/var/lib/$APP" CACHE="$R/var/cache/$APP"
readonly UNIT_DIR="$R/etc/systemd/system"
readonly VENV="$OPT/venv"
export PIP_DISABLE_PIP_VERSION_CHECK=1 PIP_NO_INPUT=1

if ((REAL && !DRY_RUN)) && [[ "$(id -u)" != 0 ]]; then
    die "installing into / needs root (sudo), or use --root DIR / --dry-run"
fi

# run CMD...: print it, and run it unless --dry-run
run() {
    echo "+ $*"
    ((DRY_RUN)) || "$@"
}

# skip WHAT: an action that only a real install does
skip() {
    echo "- skipped (--root): $*"
}

systemctl_() {
    if ((REAL)); then
        run systemctl "$@"
    else
        run systemctl --root="$ROOT" "$@"
    fi
}

# board.toml adapted to UAV $1: uav.index and the flight-log folder
adapt_config() {
    awk -v idx="$1" -v logdir="/var/lib/$APP/logs" '
        /^\[/ { section = $1 }
        section == "[uav]" && /^index[ \t]*=/ {
            print "index = " idx "                          # this airframe'\''s place in the team; sysid = index + 1"
            next
        }
        section == "[log]" && /^dir[ \t]*=/ { print "dir = \"" logdir "\""; next }
        { print }
    ' "$SCRIPT_DIR/config/board.toml"
}

# install_new SRC DEST MODE: copy unless DEST exists (configuration is never overwritten)
install_new() {
    if [[ -e "$2" ]]; then
        echo "= kept $2 (exists)"
    else
        run install -m "$3" "$1" "$2"
    fi
}

install_package() {
    local py="$VENV/bin/python" pkg="$WHEEL"
    # shellcheck disable=SC2086  # PIP_ARGS is a list of words
    if [[ -z "$pkg" ]]; then
        if ((DRY_RUN)); then
            BUILD_DIR="<temporary folder>"
        else
            BUILD_DIR="$(mktemp -d)"
            trap 'rm -rf "$BUILD_DIR"' EXIT
        fi
        run "$py" -m pip wheel --quiet --no-deps $PIP_ARGS --wheel-dir "$BUILD_DIR" "$SOURCE"
        if ((DRY_RUN)); then
            pkg="$BUILD_DIR/uav_search-*.whl"
        else
            pkg="$(ls "$BUILD_DIR"/uav_search-*.whl)"
        fi
    fi
    run "$py" -m pip install --quiet $PIP_ARGS "$pkg"                            # with its dependencies
    run "$py" -m pip install --quiet --no-deps --force-reinstall $PIP_ARGS "$pkg"  # this build's code
}

do_install() {
    [[ -z "$WHEEL" || -f "$WHEEL" ]] || bad_option "--wheel $WHEEL: no such file"
    [[ -n "$WHEEL" || -f "$SOURCE/pyproject.toml" ]] || bad_option "--source $SOURCE: no pyproject.toml"
    if [[ -n "$WHEEL" ]]; then WHEEL="$(cd "$(dirname "$WHEEL")" && pwd)/$(basename "$WHEEL")"; fi
    command -v "$PYTHON" >/dev/null || bad_option "no $PYTHON (give --python)"
    "$PYTHON" -c 'import sys; sys.exit(sys.version_info < (3, 11))' ||
        bad_option "$PYTHON is $("$PYTHON" -V 2>&1); the companion needs Python >= 3.11 (give --python)"
    command -v systemctl >/dev/null || die "no systemctl: the board needs systemd"
    [[ -f /etc/debian_version ]] || echo "install.sh: not a Debian-like system; going on" >&2
    echo "installing $APP into ${ROOT} ($(uname -m), $("$PYTHON" -V 2>&1))"

    if ((REAL)); then
        if getent passwd "$APP" >/dev/null; then
            echo "= kept user $APP (exists)"
        else
            run useradd --system --user-group --home-dir "/var/lib/$APP" --no-create-home \
                --shell /usr/sbin/nologin --comment "uav-search companion" "$APP"
        fi
        local group
        for group in dialout video; do  # the serial port and the camera
            if getent group "$group" >/dev/null; then run usermod --append --groups "$group" "$APP"; fi
        done
    else
        skip "useradd --system --user-group ... $APP; usermod --append --groups dialout,video $APP"
    fi

    run install -d -m 0755 "$OPT" "$OPT/hil" "$OPT/docs" "$UNIT_DIR"
    run install -d -m 0750 "$ETC" "$STATE" "$STATE/logs" "$CACHE"
    if [[ -x "$VENV/bin/python" ]] && "$VENV/bin/python" -c '' 2>/dev/null; then
        echo "= kept venv $VENV (exists)"
    else
        run "$PYTHON" -m venv "$VENV"
    fi
    install_package
    local script
    for script in "$SCRIPT_DIR"/hil/check_*.py; do  # run by the venv's interpreter
        echo "+ sed '1s|.*|#!/opt/$APP/venv/bin/python|' $script > $OPT/hil/$(basename "$script")"
        if ((!DRY_RUN)); then
            sed "1s|.*|#!/opt/$APP/venv/bin/python|" "$script" >"$OPT/hil/$(basename "$script")"
            chmod 0755 "$OPT/hil/$(basename "$script")"
        fi
    done
    run install -m 0644 "$SCRIPT_DIR/hil/_common.py" "$OPT/hil/_common.py"  # what the checks share
    run install -m 0644 "$CHECKOUT/docs/DEPLOY.md" "$OPT/docs/DEPLOY.md"
    install_new "$CHECKOUT/scenarios/scenario_one.toml" "$ETC/scenario.toml" 0640
    if [[ -n "$UAV" ]]; then
        local config="$ETC/uav$UAV.toml"
        if [[ -e "$config" ]]; then
            echo "= kept $config (exists)"
        else
            echo "+ adapt $SCRIPT_DIR/config/board.toml > $config (uav.index = $UAV)"
            if ((!DRY_RUN)); then
                adapt_config "$UAV" >"$config.new"
                chmod 0640 "$config.new"
                mv "$config.new" "$config"
            fi
        fi
        # the configuration must load with the installed code
        run "$VENV/bin/python" -c 'import sys; from companion.config import load_config; load_config(sys.argv[1])' \
            "$config"
    fi
    run install -m 0644 "$SCRIPT_DIR/systemd/$UNIT_TEMPLATE" "$UNIT_DIR/$UNIT_TEMPLATE"

    if ((REAL)); then
        run chown -R "root:$APP" "$ETC"
        run chown -R "$APP:$APP" "$STATE" "$CACHE"
        run systemctl daemon-reload
    else
        skip "chown -R root:$APP $ETC; chown -R $APP:$APP $STATE $CACHE; systemctl daemon-reload"
    fi
    if [[ -n "$UAV" ]]; then
        systemctl_ enable "uav-companion@$UAV.service"
        if ((REAL && !DRY_RUN)) && systemctl is-active --quiet "uav-companion@$UAV.service"; then
            echo "install.sh: uav-companion@$UAV is running the old code: restart it when it is on the ground"
        fi
        echo "done: systemctl start uav-companion@$UAV; journalctl -u uav-companion@$UAV -f"
    else
        echo "done: no UAV enabled (give --uav N to write /etc/$APP/uav<N>.toml and enable uav-companion@<N>)"
    fi
}

do_uninstall() {
    local link instance
    echo "removing $APP from ${ROOT}"
    for link in "$UNIT_DIR"/*.wants/uav-companion@*.service; do
        [[ -L "$link" ]] || continue
        instance="$(basename "$link")"
        if ((REAL)); then
            systemctl_ disable --now "$instance"
        else
            systemctl_ disable "$instance"
        fi
    done
    if ((REAL)); then
        run systemctl stop "uav-companion@*.service"  # instances started by hand, not enabled
    fi
    run rm -f "$UNIT_DIR/$UNIT_TEMPLATE"
    if ((REAL)); then
        run systemctl daemon-reload
    fi
    run rm -rf "$OPT"
    if ((PURGE)); then
        run rm -rf "$ETC" "$STATE" "$CACHE"
        if ((REAL)) && getent passwd "$APP" >/dev/null; then
            run userdel "$APP"
        elif ((!REAL)); then
            skip "userdel $APP"
        fi
    else
        echo "= kept $ETC (configuration), $STATE (flight logs) and the user $APP (--purge removes them)"
    fi
    echo "done"
}

if ((UNINSTALL)); then
    do_uninstall
else
    do_install
fi
