"""The SocketCAN VM runner's pure parts (scripts/socketcan_vm), without a VM: the cpio writer, the ELF
readers, the module load order, the guest script and environment, the qemu command line, exit codes."""

from __future__ import annotations

import gzip
import lzma
import os
import shutil
import stat
import struct
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "scripts"))

from socketcan_vm import apt, canutils, common, elf, guest, initramfs, kernel, vm  # noqa: E402
from socketcan_vm.cli import main, parse_args, precollect, source_dirs  # noqa: E402

# ------------------------------------------------------------------------------------------ helpers


def read_newc(data: bytes) -> list[dict[str, object]]:
    """A strict reader of newc archives: every entry's fields, name and data; checks the 4-byte padding."""
    entries: list[dict[str, object]] = []
    off = 0
    while True:
        assert data[off : off + 6] == b"070701", f"bad magic at {off}"
        fields = [int(data[off + 6 + 8 * i : off + 14 + 8 * i], 16) for i in range(13)]
        ino, mode, uid, gid, nlink, mtime, size, _, _, rmaj, rmin, namesize, check = fields
        name_start = off + 110
        name = data[name_start : name_start + namesize]
        assert name.endswith(b"\0")
        off = name_start + namesize
        assert data[off : off + (-off % 4)] == b"\0" * (-off % 4)
        off += -off % 4
        body = data[off : off + size]
        off += size
        assert data[off : off + (-off % 4)] == b"\0" * (-off % 4)
        off += -off % 4
        entry = {"name": name[:-1].decode(), "mode": mode, "data": body, "rdev": (rmaj, rmin),
                 "uid": uid, "gid": gid, "nlink": nlink, "mtime": mtime, "ino": ino, "check": check}
        entries.append(entry)
        if entry["name"] == "TRAILER!!!":
            assert off == len(data), "bytes after the trailer"
            return entries


def make_elf(sections: dict[str, bytes], notes: bytes = b"") -> bytes:
    """A minimal little-endian ELF64: the given sections (+ .shstrtab) and, if given, one PT_NOTE."""
    names = [*sections, ".shstrtab"]
    shstrtab = b"\0" + b"".join(n.encode() + b"\0" for n in names)
    name_off = {n: shstrtab.index(b"\0" + n.encode() + b"\0") + 1 for n in names}
    blobs = [*sections.values(), shstrtab]
    body = bytearray(64)
    phoff = phnum = 0
    if notes:
        phoff, phnum = len(body), 1
        body += bytes(56)
        note_off = len(body)
        body += notes
        struct.pack_into("<IIQQQQQQ", body, phoff, 4, 0, note_off, 0, 0, len(notes), len(notes), 4)
    offsets = []
    for blob in blobs:
        offsets.append(len(body))
        body += blob
    body += bytes(-len(body) % 8)
    shoff = len(body)
    body += bytes(64)  # the null section
    for n, blob, o in zip(names, blobs, offsets):
        body += struct.pack("<IIQQQQIIQQ", name_off[n], 3 if n == ".shstrtab" else 1, 0, 0, o, len(blob), 0, 0, 1, 0)
    body[0:16] = b"\x7fELF\x02\x01\x01" + bytes(9)
    struct.pack_into("<HHIQQQIHHHHHH", body, 16, 1, 62, 1, 0, phoff, shoff, 0, 64, 56, phnum, 64,
                     len(names) + 1, len(names))
    return bytes(body)


def note(name: bytes, ntype: int, desc: bytes) -> bytes:
    namez = name + b"\0"
    return (struct.pack("<III", len(namez), len(desc), ntype) + namez + bytes(-len(namez) % 4)
            + desc + bytes(-len(desc) % 4))


def module(depends: str = "", name: str = "m") -> bytes:
    return make_elf({".text": b"\x90" * 4, ".modinfo": f"license=GPL\0depends={depends}\0name={name}\0".encode()})


def busybox() -> str | None:
    cached = common.cache_dir() / "busybox" / "busybox"
    return shutil.which("busybox") or (str(cached) if os.access(cached, os.X_OK) else None)


# --------------------------------------------------------------------------------------------- cpio


def test_cpio_entries_are_newc_with_padding_and_a_trailer() -> None:
    c = initramfs.Cpio()
    c.dir("bin")
    c.file("bin/x", b"hello", 0o755)  # 5 bytes: data padding needed
    c.symlink("bin/sh", "x")
    c.chardev("dev/console", 5, 1)
    entries = read_newc(c.bytes())
    assert [e["name"] for e in entries] == ["bin", "bin/x", "bin/sh", "dev/console", "TRAILER!!!"]
    by = {e["name"]: e for e in entries}
    assert by["bin"]["mode"] == stat.S_IFDIR | 0o755
    assert by["bin/x"]["mode"] == stat.S_IFREG | 0o755 and by["bin/x"]["data"] == b"hello"
    assert by["bin/sh"]["mode"] == stat.S_IFLNK | 0o777 and by["bin/sh"]["data"] == b"x"
    assert by["dev/console"]["mode"] == stat.S_IFCHR | 0o600 and by["dev/console"]["rdev"] == (5, 1)
    assert len({e["ino"] for e in entries[:-1]}) == 4  # distinct inodes: no accidental hard links
    assert by["TRAILER!!!"]["ino"] == 0


def test_cpio_archive_is_read_by_busybox(tmp_path: Path) -> None:
    bb = busybox()
    if bb is None:
        pytest.skip("no busybox here (nor in the VM cache)")
    c = initramfs.Cpio()
    c.dir("d")
    c.file("d/f", b"payload\n")
    c.symlink("d/l", "f")
    archive = tmp_path / "a.cpio"
    archive.write_bytes(c.bytes())
    listed = subprocess.run([bb, "cpio", "-t"], stdin=archive.open("rb"), capture_output=True, check=True)
    assert listed.stdout.decode().split() == ["d", "d/f", "d/l"]
    out = tmp_path / "out"
    out.mkdir()
    subprocess.run([bb, "cpio", "-i", "-d"], stdin=archive.open("rb"), cwd=out, capture_output=True, check=True)
    assert (out / "d/f").read_bytes() == b"payload\n"
    assert os.readlink(out / "d/l") == "f"


def test_initramfs_has_init_busybox_applets_and_the_modules_in_order() -> None:
    order = "a required\nb optional\n"
    entries = read_newc(initramfs.build_initramfs(b"BB", {"a": b"A", "b": b"B"}, order))
    by = {e["name"]: e for e in entries}
    assert by["init"]["mode"] == stat.S_IFREG | 0o755 and by["init"]["data"] == initramfs.INIT_SCRIPT.encode()
    assert by["bin/busybox"]["data"] == b"BB"
    assert all(by[f"bin/{a}"]["data"] == b"busybox" for a in initramfs.BUSYBOX_APPLETS)
    assert by["modules/order"]["data"] == order.encode()
    assert (by["modules/a.ko"]["data"], by["modules/b.ko"]["data"]) == (b"A", b"B")
    assert by["dev/null"]["rdev"] == (1, 3) and by["dev/console"]["rdev"] == (5, 1)


def test_init_script_mounts_with_cache_loose_and_makes_a_can_fd_vcan0() -> None:
    s = initramfs.INIT_SCRIPT
    assert "__" not in s.replace("__CHANNEL__", "")  # every placeholder replaced
    assert "cache=loose" in s and "version=9p2000.L" in s
    assert "ip link add dev vcan0 type vcan" in s and "ip link set vcan0 mtu 72" in s
    assert f"$H{common.GUEST_TMP}/tmp" in s


def test_init_script_is_valid_sh() -> None:
    subprocess.run(["sh", "-n"], input=initramfs.INIT_SCRIPT.encode(), check=True)


# ---------------------------------------------------------------------------------------------- ELF


def test_modinfo_reads_the_modinfo_section() -> None:
    ko = make_elf({".text": b"\0" * 8, ".modinfo": b"license=GPL\0depends=can,can-dev\0name=vcan\0alias=x\0alias=y\0"})
    info = elf.modinfo(ko)
    assert info["depends"] == "can,can-dev" and info["name"] == "vcan"
    assert info["alias"] == "x"  # the first of a repeated key
    assert elf.modinfo(make_elf({".text": b""})) == {}


def test_elf_sections_refuses_what_is_not_elf64() -> None:
    with pytest.raises(ValueError):
        elf.elf_sections(b"MZ" + bytes(100))
    with pytest.raises(ValueError):
        elf.elf_sections(b"\x7fELF\x01" + bytes(100))  # ELF32


def test_pvh_note_is_detected_only_when_present() -> None:
    other = note(b"GNU", 3, b"\x01\x02\x03")
    assert elf.elf_has_pvh_note(make_elf({".text": b""}, other + note(b"Xen", 18, b"\0\0\0\x01")))
    assert not elf.elf_has_pvh_note(make_elf({".text": b""}, other + note(b"Xen", 17, b"\0" * 4)))
    assert not elf.elf_has_pvh_note(make_elf({".text": b""}))
    assert not elf.elf_has_pvh_note(b"not an elf at all")


def test_vmlinux_is_found_inside_a_compressed_image() -> None:
    vmlinux = make_elf({".text": b"\x90" * 64})
    decoy = b"\xfd7zXZ\x00garbage"  # the xz magic, but no stream: skipped
    xz = b"bzImage-header" + decoy + lzma.compress(vmlinux, format=lzma.FORMAT_XZ) + b"trailing"
    assert elf.extract_vmlinux(xz) == vmlinux
    assert elf.extract_vmlinux(b"hdr" + gzip.compress(vmlinux)) == vmlinux
    assert elf.extract_vmlinux(b"hdr" + lzma.compress(b"not an elf", format=lzma.FORMAT_XZ)) is None
    assert elf.extract_vmlinux(b"nothing compressed here") is None


def test_read_module_decompresses_xz_and_gz(tmp_path: Path) -> None:
    ko = module()
    (tmp_path / "a.ko").write_bytes(ko)
    (tmp_path / "b.ko.xz").write_bytes(lzma.compress(ko))
    (tmp_path / "c.ko.gz").write_bytes(gzip.compress(ko))
    assert {elf.read_module(tmp_path / n) for n in ("a.ko", "b.ko.xz", "c.ko.gz")} == {ko}


# ------------------------------------------------------------------------------------------ modules


def test_module_names_are_normalized() -> None:
    assert kernel.module_name("can-raw.ko.xz") == "can_raw"
    assert kernel.module_name("9pnet_virtio.ko") == "9pnet_virtio"
    assert kernel.module_name("vcan.ko.zst") == "vcan"


def test_load_order_puts_dependencies_first_and_marks_shared_ones_required() -> None:
    mods = {
        "vcan": module("can_dev"),
        "can_dev": module(""),
        "can_raw": module("can"),
        "can": module(""),
        "can_isotp": module("can,helper"),
        "helper": module(""),
        "9p": module("9pnet,netfs"),
        "9pnet": module(""),
    }
    order = kernel.load_order(
        [("can_isotp", False), ("can-raw", True), ("vcan", True), ("9p", True), ("gone", False)],
        mods,
        builtin=["netfs"],
    )
    names = [n for n, _ in order]
    assert names == ["can", "can_raw", "can_dev", "vcan", "9pnet", "9p", "helper", "can_isotp"]
    assert dict(order) == {"can": True, "can_raw": True, "can_dev": True, "vcan": True, "9pnet": True,
                           "9p": True, "helper": False, "can_isotp": False}


def test_load_order_fails_for_a_missing_required_module_or_a_cycle() -> None:
    with pytest.raises(common.Unavailable, match="no module vcan"):
        kernel.load_order([("vcan", True)], {})
    with pytest.raises(common.Unavailable, match="no module can_dev"):
        kernel.load_order([("vcan", True)], {"vcan": module("can-dev")})
    with pytest.raises(common.Unavailable, match="cycle"):
        kernel.load_order([("a", True)], {"a": module("b"), "b": module("a")})


def test_load_order_reads_modules_through_a_callable_once() -> None:
    calls: list[str] = []
    mods = {"a": module("c"), "b": module("c"), "c": module()}

    def get(name: str) -> bytes | None:
        calls.append(name)
        return mods.get(name)

    assert [n for n, _ in kernel.load_order([("a", True), ("b", True)], get)] == ["c", "a", "b"]
    assert sorted(calls) == ["a", "b", "c"]


def test_depends_of_the_kernel_metapackage() -> None:
    show = "Package: linux-image-amd64\nDepends: linux-image-6.1.0-58-amd64 (= 6.1.194-1), foo | bar\nX: y\n"
    assert apt.depends(show) == ["linux-image-6.1.0-58-amd64", "foo", "bar"]
    assert apt.depends("Package: x\n") == []


def test_a_prepared_kernel_is_read_back(tmp_path: Path) -> None:
    (tmp_path / "modules").mkdir()
    assert kernel.load_kernel(tmp_path) is None
    (tmp_path / "info.json").write_text('{"kver": "6.1.0-9-amd64", "pkg": "p", "version": "v", '
                                        '"image": "vmlinux", "pvh": true}')
    assert kernel.load_kernel(tmp_path) is None  # no image, no order yet
    (tmp_path / "vmlinux").write_bytes(b"x")
    (tmp_path / "modules" / "order").write_text("can required\n")
    k = kernel.load_kernel(tmp_path)
    assert k is not None and k.kver == "6.1.0-9-amd64" and k.image == tmp_path / "vmlinux" and k.pvh


# -------------------------------------------------------------------------------------- guest and VM


def test_guest_env_says_vm_and_passes_only_chosen_host_variables() -> None:
    host = {"TDC_HIL_FOO": "1", "TDC_HIL_VM_CACHE": "/c", "PYTHONHOME": "/h", "PYTEST_ADDOPTS": "-x",
            "SECRET": "s", "HOME": "/root", "CI": "true", "LANG": "en_US.UTF-8"}
    env = guest.guest_env("/v", host, tty=False, columns=99)
    assert (env["TDC_HIL_SOCKETCAN"], env["TDC_HIL_CAN_CHANNEL"], env["TDC_HIL_IN_VM"]) == ("vm", "vcan0", "1")
    assert env["PATH"].startswith("/v/bin:") and env["VIRTUAL_ENV"] == "/v"
    assert env["HOME"] == f"{common.GUEST_TMP}/home" and env["TMPDIR"] == f"{common.GUEST_TMP}/tmp"
    assert env["TDC_HIL_FOO"] == "1" and env["PYTEST_ADDOPTS"] == "-x" and env["CI"] == "true"
    assert "SECRET" not in env and "TDC_HIL_VM_CACHE" not in env and "PYTHONHOME" not in env
    assert env["PYTHONUNBUFFERED"] == "1" and env["TERM"] == "dumb" and env["COLUMNS"] == "99"
    assert "PYTHONUNBUFFERED" not in guest.guest_env("/v", {}, tty=True, columns=80)
    assert guest.guest_env("/v", {"TDC_HIL_IN_VM": "0"}, tty=True, columns=80)["TDC_HIL_IN_VM"] == "1"


@pytest.mark.parametrize("tty", [False, True])
def test_guest_script_runs_pytest_in_cwd_and_returns_its_status(tmp_path: Path, tty: bool) -> None:
    """The generated script, run by sh here with a stand-in python: cwd, arguments, env, exit status."""
    fake = tmp_path / "venv" / "bin" / "python"
    fake.parent.mkdir(parents=True)
    fake.write_text('#!/bin/sh\necho "cwd=$(pwd) args=$* in_vm=$TDC_HIL_IN_VM"\nexit 3\n')
    fake.chmod(0o755)
    work = tmp_path / "repo dir"
    work.mkdir()
    env = guest.guest_env(str(fake.parent.parent), {}, tty=tty, columns=80)
    script = guest.guest_script(tmp_path, str(work), str(fake), ["-m", "socketcan", "-k", "a b"], env, tty)
    p = subprocess.run(["sh", "-c", script], capture_output=True, text=True, env={"PATH": "/usr/bin:/bin"})
    assert p.returncode == 3
    assert p.stdout.strip() == f"cwd={work} args=-m pytest -m socketcan -k a b in_vm=1"
    assert (tmp_path / "pytest-started").exists()
    assert (tmp_path / "pytest-rc").exists() == (not tty)


def test_guest_script_reports_a_missing_python(tmp_path: Path) -> None:
    script = guest.guest_script(tmp_path, str(tmp_path), str(tmp_path / "nope"), [], {}, tty=False)
    p = subprocess.run(["sh", "-c", script], capture_output=True, text=True)
    assert p.returncode == 121 and "no " in p.stdout
    assert not (tmp_path / "pytest-started").exists()


def test_qemu_command_is_multithreaded_tcg_with_rmem_and_the_shared_root(tmp_path: Path) -> None:
    cmd = vm.qemu_command("/usr/bin/qemu-system-x86_64", Path("/k,1/vmlinux"), tmp_path / "i.cpio", tmp_path)
    joined = " ".join(cmd)
    assert cmd[cmd.index("-accel") + 1] == "tcg,thread=multi" and cmd[cmd.index("-smp") + 1] == "2"
    assert cmd[cmd.index("-kernel") + 1] == "/k,,1/vmlinux"  # commas doubled for qemu
    append = cmd[cmd.index("-append") + 1]
    assert f"sysctl.net.core.rmem_default={common.RMEM_DEFAULT}" in append and common.RMEM_DEFAULT == 4 << 20
    assert f"tdchil_run={tmp_path}" in append and "console=ttyS0" in append
    assert "local,path=/,mount_tag=hostroot,security_model=none,multidevs=remap" in joined
    assert "kvm" not in joined
    assert cmd[cmd.index("-cpu") + 1] == "max,avx2=off"   # QEMU 7.2's TCG faults on numpy's AVX2 argsort


def test_guest_path_has_the_tools_after_the_venv() -> None:
    env = guest.guest_env("/v", {}, tty=False, columns=80, tools=["/c/can-utils/1/bin"])
    assert env["PATH"].startswith("/v/bin:/c/can-utils/1/bin:/usr/local/sbin:")


def test_can_utils_are_unpacked_once_into_the_cache_by_version(tmp_path: Path) -> None:
    class FakeApt:
        downloads = 0

        def known(self, pkg: str) -> str:
            assert pkg == "can-utils"
            return "1:2020.11.0-1"

        def download_extract(self, pkg: str, work: Path) -> Path:
            self.downloads += 1
            (work / "root" / "usr" / "bin").mkdir(parents=True)
            for tool in canutils.TOOLS:
                (work / "root" / "usr" / "bin" / tool).write_text(tool)
            return work / "root"

    (tmp_path / "tmp").mkdir()
    fake = FakeApt()
    bindir = canutils.ensure_can_utils(tmp_path, fake)  # type: ignore[arg-type]
    assert bindir == tmp_path / "can-utils" / "1_2020.11.0-1" / "bin"
    assert sorted(p.name for p in bindir.iterdir()) == sorted(canutils.TOOLS)
    assert canutils.ensure_can_utils(tmp_path, fake) == bindir and fake.downloads == 1   # cached


def test_console_is_cleaned_of_carriage_returns_and_escapes() -> None:
    assert vm.clean_console(b"\x1b[0;32mok\x1b[0m\r\nline two\r\n\x1bc") == ["ok", "line two"]


def test_outcome_is_pytest_status_or_vm_failed(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert vm.read_outcome(tmp_path, 0, 1.0) == common.EXIT_VM_FAILED
    assert "failed to boot" in capsys.readouterr().out
    (tmp_path / "rc").write_text("120\n")
    assert vm.read_outcome(tmp_path, 0, 1.0) == common.EXIT_VM_FAILED
    assert "guest script status 120" in capsys.readouterr().out
    (tmp_path / "pytest-started").touch()
    (tmp_path / "rc").write_text("5\n")
    assert vm.read_outcome(tmp_path, 0, 1.0) == 5
    (tmp_path / "rc").unlink()
    assert vm.read_outcome(tmp_path, 0, 1.0) == common.EXIT_VM_FAILED
    assert "while pytest was running" in capsys.readouterr().out


# ---------------------------------------------------------------------------------------------- CLI


def test_exit_codes_are_outside_pytests_range() -> None:
    codes = [common.EXIT_USAGE, common.EXIT_NO_SOCKETCAN, common.EXIT_VM_FAILED, common.EXIT_TIMEOUT]
    assert codes == [20, 21, 22, 23]


def test_arguments_after_the_double_dash_go_to_pytest() -> None:
    ns = parse_args(["--venv", "v", "--timeout", "5", "--", "-m", "socketcan", "--force-vm"])
    assert ns.venv == "v" and ns.timeout == 5.0 and not ns.force_vm
    assert ns.pytest_args == ["-m", "socketcan", "--force-vm"]


def test_a_missing_venv_is_a_usage_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--venv", str(tmp_path / "none"), "--", "-q"]) == common.EXIT_USAGE
    assert "create the virtualenv first" in capsys.readouterr().out


def test_the_script_entry_point_runs_the_package(tmp_path: Path) -> None:
    p = subprocess.run([sys.executable, str(ROOT / "scripts" / "socketcan_runner.py"), "--venv",
                        str(tmp_path), "--", "-q"], capture_output=True, text=True, timeout=60)
    assert p.returncode == common.EXIT_USAGE, p.stdout + p.stderr


def test_byte_compiled_folders_skip_venvs_and_hidden_ones(tmp_path: Path) -> None:
    for d in ("pkg", ".hidden", "venv", "logs", "env1", "empty"):
        (tmp_path / d).mkdir()
        if d != "empty":
            (tmp_path / d / "x.py").write_text("")
    (tmp_path / "env1" / "pyvenv.cfg").write_text("")
    assert [d.name for d in source_dirs(tmp_path)] == ["pkg"]


def test_precollecting_caches_the_rewritten_test_modules(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("PYTHONDONTWRITEBYTECODE", "1")  # as on this machine: the host run must ignore it
    (tmp_path / "tests").mkdir()
    (tmp_path / "tests" / "test_x.py").write_text("def test_a() -> None:\n    assert 1 + 1 == 2\n")
    precollect(sys.executable, ["-m", "socketcan", "tests"], tmp_path)
    assert list((tmp_path / "tests" / "__pycache__").glob("test_x.*pytest*.pyc"))
    assert not (tmp_path / ".pytest_cache").exists()
