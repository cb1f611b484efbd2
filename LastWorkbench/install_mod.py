"""Link the checkout into FreeCAD's user Mod folder (what `make setup` calls).

The folder is asked of FreeCAD itself when it imports (getUserAppDataDir() + Mod: the
unversioned ~/.local/share/FreeCAD/Mod of 0.20 .. 1.0, the versioned .../v1-1/Mod that
1.1 picks when it exists).  A FreeCAD 1.1+ on the same machine reads the most recent
versioned folder not newer than itself (App/ApplicationDirectories.cpp:
mostRecentAvailableConfigVersion), so the link goes into every versioned folder there
too, or, without FreeCAD, where user_mod_dirs finds them.
"""
import os
import re
import sys

NAME = "LastWorkbench"
VERSIONED = re.compile(r"^v(\d+)-(\d+)$")       # versionStringForPath: fmt "v{}-{}"


def data_home(env=None):
    """FreeCAD's user data base folder: $FREECAD_USER_DATA / $FREECAD_USER_HOME when set
    (used as they are, never versioned), else $XDG_DATA_HOME/FreeCAD or
    ~/.local/share/FreeCAD.  Returns (folder, custom)."""
    env = os.environ if env is None else env
    for key in ("FREECAD_USER_DATA", "FREECAD_USER_HOME"):
        if env.get(key) and os.path.isdir(env[key]):
            return env[key], True
    base = env.get("XDG_DATA_HOME") or os.path.join(env.get("HOME") or os.path.expanduser("~"),
                                                    ".local", "share")
    return os.path.join(base, "FreeCAD"), False


def versioned_dirs(base):
    """The vX-Y folders under base, newest first, as ((X, Y), path)."""
    try:
        names = os.listdir(base)
    except OSError:
        return []
    found = [((int(m.group(1)), int(m.group(2))), os.path.join(base, n))
             for n in names if (m := VERSIONED.match(n)) and os.path.isdir(os.path.join(base, n))]
    return sorted(found, reverse=True)


def user_mod_dirs(app_data_dir=None, env=None):
    """The user Mod folders to link into, the running FreeCAD's first.

    app_data_dir: FreeCAD.getUserAppDataDir() when FreeCAD imports (None otherwise).
    Without it: the newest versioned folder when there is one (a 1.1+ install), else the
    unversioned folder (0.20 .. 1.0, and 1.1 before a migration)."""
    base, custom = data_home(env)
    dirs = []
    if app_data_dir:
        dirs.append(os.path.join(os.path.normpath(app_data_dir), "Mod"))
    if not custom:
        versions = versioned_dirs(base)
        dirs += [os.path.join(path, "Mod") for _, path in versions]
        if not app_data_dir and not versions:
            dirs.append(os.path.join(base, "Mod"))
    elif not app_data_dir:
        dirs.append(os.path.join(base, "Mod"))
    out = []
    for d in dirs:
        if os.path.normpath(d) not in [os.path.normpath(x) for x in out]:
            out.append(d)
    return out


def link(mod, root):
    """Link mod/LastWorkbench -> root (atomically); 0 when done or already there."""
    os.makedirs(mod, exist_ok=True)
    target = os.path.join(mod, NAME)
    if os.path.islink(target) and os.path.realpath(target) == os.path.realpath(root):
        return 0
    if os.path.exists(target) and not os.path.islink(target):
        print(f"install-mod: {target} exists and is not a link; leaving it alone", file=sys.stderr)
        return 1
    tmp = target + ".new"
    if os.path.lexists(tmp):
        os.unlink(tmp)
    os.symlink(os.path.realpath(root), tmp)
    os.replace(tmp, target)
    print(f"install-mod: {target} -> {os.path.realpath(root)}")
    return 0


def freecad_app_data_dir():
    try:
        from LastWorkbench.freecad_env import import_freecad
        return import_freecad().getUserAppDataDir()
    except ImportError as exc:
        print(f"install-mod: {exc}; linking into the Mod folders found on disk", file=sys.stderr)
        return None


def main(root):
    status = 0
    for mod in user_mod_dirs(freecad_app_data_dir()):
        status |= link(mod, root)
    return status


if __name__ == "__main__":
    sys.exit(main(sys.argv[1] if len(sys.argv) > 1 else os.getcwd()))
