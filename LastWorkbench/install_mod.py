"""Link the checkout into FreeCAD's user Mod folder (what `make setup` calls).

The folder is asked of FreeCAD itself, so 1.x's versioned Mod folder is found too.
"""
import os
import sys

from LastWorkbench.freecad_env import import_freecad

NAME = "LastWorkbench"


def main(root):
    FreeCAD = import_freecad()
    mod = os.path.join(FreeCAD.getUserAppDataDir(), "Mod")
    os.makedirs(mod, exist_ok=True)
    link = os.path.join(mod, NAME)
    if os.path.islink(link) and os.path.realpath(link) == os.path.realpath(root):
        return 0
    if os.path.exists(link) and not os.path.islink(link):
        print(f"install-mod: {link} exists and is not a link; leaving it alone", file=sys.stderr)
        return 1
    tmp = link + ".new"
    if os.path.lexists(tmp):
        os.unlink(tmp)
    os.symlink(os.path.realpath(root), tmp)
    os.replace(tmp, link)
    print(f"install-mod: {link} -> {os.path.realpath(root)}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1] if len(sys.argv) > 1 else os.getcwd()))
