"""install_mod: the user Mod folders of FreeCAD 0.20 .. 1.1 (unversioned, then the
versioned vX-Y folders of 1.1+), with FreeCAD faked or absent, in a scratch home."""
import os
import sys
import types

import pytest

from LastWorkbench import install_mod


@pytest.fixture
def home(tmp_path, monkeypatch):
    for key in ("FREECAD_USER_DATA", "FREECAD_USER_HOME", "XDG_DATA_HOME"):
        monkeypatch.delenv(key, raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))
    return tmp_path


def share(home, *parts):
    return os.path.join(str(home), ".local", "share", "FreeCAD", *parts)


def test_020_and_10_unversioned(home):
    """0.20 and 1.0: getUserAppDataDir() is ~/.local/share/FreeCAD/, no vX-Y folder."""
    assert install_mod.user_mod_dirs(share(home) + "/") == [share(home, "Mod")]
    assert install_mod.user_mod_dirs(None) == [share(home, "Mod")]          # no FreeCAD


def test_11_versioned(home):
    """1.1 after a migration: FreeCAD answers .../v1-1/; a v1-2 folder of a newer FreeCAD
    on the machine gets the link too; without FreeCAD, the versioned ones only (1.1 no
    longer reads the unversioned folder once a versioned one exists)."""
    for v in ("v1-1", "v1-2", "v0-9x"):
        os.makedirs(share(home, v))
    os.makedirs(share(home, "Mod"))
    assert install_mod.user_mod_dirs(share(home, "v1-1") + "/") == \
        [share(home, "v1-1", "Mod"), share(home, "v1-2", "Mod")]
    assert install_mod.user_mod_dirs(None) == [share(home, "v1-2", "Mod"), share(home, "v1-1", "Mod")]
    # the unversioned one when FreeCAD itself says so (0.20 next to a 1.1)
    assert install_mod.user_mod_dirs(share(home) + "/")[0] == share(home, "Mod")


def test_custom_and_xdg(home, monkeypatch, tmp_path):
    custom = tmp_path / "portable"
    custom.mkdir()
    monkeypatch.setenv("FREECAD_USER_HOME", str(custom))
    assert install_mod.user_mod_dirs(None) == [str(custom / "Mod")]          # never versioned
    monkeypatch.delenv("FREECAD_USER_HOME")
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "xdg"))
    assert install_mod.user_mod_dirs(None) == [str(tmp_path / "xdg" / "FreeCAD" / "Mod")]


def test_main_links_where_a_faked_11_says(home, monkeypatch, tmp_path):
    """main() asks FreeCAD (here a fake 1.1 answering its versioned folder), links there
    and replaces a stale link (a moved checkout); a second run changes nothing."""
    os.makedirs(share(home, "v1-1", "Mod"))
    stale = share(home, "v1-1", "Mod", "LastWorkbench")
    os.symlink(str(tmp_path / "gone"), stale)
    fake = types.SimpleNamespace(getUserAppDataDir=lambda: share(home, "v1-1") + "/",
                                 Version=lambda: ["1", "1", "0"])
    monkeypatch.setitem(sys.modules, "FreeCAD", fake)
    root = tmp_path / "checkout"
    root.mkdir()
    assert install_mod.main(str(root)) == 0
    assert os.path.realpath(stale) == str(root)
    assert not os.path.exists(share(home, "Mod"))              # 1.1 does not read it
    assert install_mod.main(str(root)) == 0 and os.path.realpath(stale) == str(root)


def test_main_leaves_a_real_folder_alone(home, monkeypatch, tmp_path):
    os.makedirs(share(home, "Mod", "LastWorkbench"))          # a copy, not a link
    fake = types.SimpleNamespace(getUserAppDataDir=lambda: share(home) + "/")
    monkeypatch.setitem(sys.modules, "FreeCAD", fake)
    assert install_mod.main(str(tmp_path)) == 1
    assert os.path.isdir(share(home, "Mod", "LastWorkbench")) and \
        not os.path.islink(share(home, "Mod", "LastWorkbench"))
