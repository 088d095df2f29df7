"""The sandbox a submitted policy runs in: kernel isolation layers entered before its code loads.

Layers, each failing closed (:class:`JailError` names the layer and the reason):

1. **Namespaces** (``unshare``): a fresh user namespace (the policy's uid is unprivileged inside,
   and it holds no capability outside it), PID namespace (the policy is PID 1 of its own tree:
   the scorer and every other process do not exist for it, and when PID 1 dies the kernel kills
   the whole tree), mount, network (no interface but a down loopback), IPC and UTS namespaces.
2. **Mounts**: a fresh ``/proc`` of the new PID namespace, a private ``/tmp`` and ``/dev/shm``
   (small tmpfs), and empty read-only tmpfs over every folder ``hide`` names (the scorer's
   modules, the evaluation data).
3. **Landlock**: the whole file system is unreadable except the paths ``read`` names (the Python
   runtime and the installed packages, the submission's folder), and unwritable except the
   private ``/tmp`` and ``/dev/shm``.
4. **Resource limits**: address space, file size, open files, CPU time, no core dumps.
5. **no_new_privs** and a **seccomp** filter: no ptrace, no ``process_vm_readv/writev``, no new
   processes (threads only), no exec, no new namespaces or mounts, no new sockets or
   ``connect`` (unix stream pairs only), no inotify, fanotify or POSIX message queues, no kernel
   keyrings, BPF, perf events, io_uring or userfaultfd.

:func:`enter` runs in the policy's own process (``benchmark.policies.worker``); it forks once,
and only the child (PID 1 in the new namespace) returns. The parent waits and exits with its
status, holding nothing. Everything here is the kernel's; the audit hook of earlier versions is
gone: a hook inside Python is no boundary.
"""

from __future__ import annotations

import ctypes
import errno
import os
import resource
import signal
import sys
from dataclasses import dataclass, field

CLONE_NEWNS = 0x00020000
CLONE_NEWUTS = 0x04000000
CLONE_NEWIPC = 0x08000000
CLONE_NEWUSER = 0x10000000
CLONE_NEWPID = 0x20000000
CLONE_NEWNET = 0x40000000
CLONE_THREAD = 0x00010000
MS_RDONLY, MS_NOSUID, MS_NODEV, MS_NOEXEC = 1, 2, 4, 8
MS_REC, MS_PRIVATE, MS_BIND, MS_REMOUNT = 0x4000, 1 << 18, 4096, 32
PR_SET_PDEATHSIG, PR_SET_DUMPABLE = 1, 4
INSIDE_UID = 1000  # the policy's uid (and gid) inside its user namespace

# Denied with EPERM (ENOSYS for clone3, so that libc falls back to clone, filtered by flags).
DENIED_SYSCALLS = (
    "ptrace",
    "process_vm_readv",
    "process_vm_writev",
    "fork",
    "vfork",
    "execve",
    "execveat",
    "unshare",
    "setns",
    "mount",
    "umount2",
    "pivot_root",
    "chroot",
    "keyctl",
    "add_key",
    "request_key",
    "bpf",
    "perf_event_open",
    "userfaultfd",
    "io_uring_setup",
    "io_uring_enter",
    "io_uring_register",
    "kcmp",
    "open_by_handle_at",
    "name_to_handle_at",
    # the new mount API: a clone of a mount tree sees under the tmpfs that hides the scorer's
    "open_tree",
    "open_tree_attr",
    "move_mount",
    "fsopen",
    "fsconfig",
    "fsmount",
    "fspick",
    "mount_setattr",
    # memory outside the address-space limit
    "memfd_create",
    "memfd_secret",
    "shmget",
    # leaving the process group, whose end the scorer's kill relies on
    "setsid",
    "setpgid",
    # new sockets and connections: Landlock does not govern connect() to a unix socket file,
    # so a socket of the policy's own could reach the host's (a session bus, docker.sock). Its
    # one socket to the scorer is inherited; socketpair() stays, for unix stream pairs.
    "socket",
    "connect",
    # per-user kernel tables shared with the scorer's user (and a view of its file activity)
    "inotify_init",
    "inotify_init1",
    "inotify_add_watch",
    "fanotify_init",
    "fanotify_mark",
    "mq_open",
)
AF_UNIX = 1
SOCK_TYPE_MASK, SOCK_STREAM = 0xF, 1
OTHER_SOCK_TYPES = (2, 3, 4, 5, 6, 10)  # dgram, raw, rdm, seqpacket, dccp, packet
PR_SET_PDEATHSIG_ARG = 1
MOUNT_ATTR_RDONLY, MOUNT_ATTR_NOSUID, MOUNT_ATTR_NODEV = 1, 2, 4
AT_FDCWD, AT_RECURSIVE = -100, 0x8000
SYS_MOUNT_SETATTR = 442  # the same number on every architecture (new syscalls are unified)
PR_CAPBSET_DROP, PR_CAP_AMBIENT, PR_CAP_AMBIENT_CLEAR_ALL = 24, 47, 4
CAP_LAST = 63


class JailError(RuntimeError):
    """A layer of the sandbox could not be set up; the message names it and why."""


@dataclass
class JailSpec:
    """What the sandbox lets the policy see: ``read`` (read and execute), ``hide`` (empty)."""

    read: list[str] = field(default_factory=list)
    hide: list[str] = field(default_factory=list)
    keep: list[str] = field(default_factory=list)  # folders to keep visible under /tmp
    memory_mb: int = 4096
    cpu_seconds: int = 3600
    tmp_mb: int = 256
    max_threads: int = 256


def _libc() -> ctypes.CDLL:
    return ctypes.CDLL(None, use_errno=True)


def _check(ret: int, what: str) -> None:
    if ret != 0:
        e = ctypes.get_errno()
        raise JailError(f"{what}: {os.strerror(e)} (errno {errno.errorcode.get(e, e)})")


def _write(path: str, text: str) -> None:
    with open(path, "w") as f:
        f.write(text)


def _namespaces(libc: ctypes.CDLL) -> None:
    uid, gid = os.geteuid(), os.getegid()
    flags = CLONE_NEWUSER | CLONE_NEWNS | CLONE_NEWPID | CLONE_NEWNET | CLONE_NEWIPC | CLONE_NEWUTS
    _check(libc.unshare(flags), "namespaces: unshare(user, mount, pid, net, ipc, uts)")
    try:
        _write("/proc/self/setgroups", "deny")
        _write("/proc/self/uid_map", f"{INSIDE_UID} {uid} 1")
        _write("/proc/self/gid_map", f"{INSIDE_UID} {gid} 1")
    except OSError as e:
        raise JailError(f"namespaces: mapping the policy's uid: {e}") from None


def _mount(libc: ctypes.CDLL, src: str, target: str, fstype: str | None, flags: int, data: str):
    ret = libc.mount(
        src.encode(), target.encode(), fstype.encode() if fstype else None, flags, data.encode()
    )
    _check(ret, f"mounts: mount {fstype or 'bind'} on {target}")


class _MountAttr(ctypes.Structure):
    _fields_ = [
        ("attr_set", ctypes.c_uint64),
        ("attr_clr", ctypes.c_uint64),
        ("propagation", ctypes.c_uint64),
        ("userns_fd", ctypes.c_uint64),
    ]


def _read_only_everywhere(libc: ctypes.CDLL) -> None:
    """Every inherited mount read-only and nosuid: the policy's uid is the scorer's outside,
    so without this it could chmod, chown, utime or setxattr the scorer's files, which Landlock
    does not govern."""
    attr = _MountAttr(MOUNT_ATTR_RDONLY | MOUNT_ATTR_NOSUID, 0, 0, 0)  # devices: Landlock
    ret = libc.syscall(
        ctypes.c_long(SYS_MOUNT_SETATTR),
        ctypes.c_int(AT_FDCWD),
        ctypes.c_char_p(b"/"),
        ctypes.c_uint(AT_RECURSIVE),
        ctypes.byref(attr),
        ctypes.c_size_t(ctypes.sizeof(attr)),
    )
    _check(ret, "mounts: every inherited mount read-only (mount_setattr)")


def _drop_capabilities(libc: ctypes.CDLL) -> None:
    """No capability left, in any set: a process is root of its user namespace when it enters
    it, and with CAP_SYS_ADMIN there it could look under the mounts that hide the scorer."""
    for cap in range(CAP_LAST + 1):
        libc.prctl(PR_CAPBSET_DROP, cap, 0, 0, 0)  # past the last one the kernel knows: EINVAL
    libc.prctl(PR_CAP_AMBIENT, PR_CAP_AMBIENT_CLEAR_ALL, 0, 0, 0)

    class Header(ctypes.Structure):
        _fields_ = [("version", ctypes.c_uint32), ("pid", ctypes.c_int)]

    class Data(ctypes.Structure):
        _fields_ = [
            ("effective", ctypes.c_uint32),
            ("permitted", ctypes.c_uint32),
            ("inheritable", ctypes.c_uint32),
        ]

    header, data = Header(0x20080522, 0), (Data * 2)()  # _LINUX_CAPABILITY_VERSION_3
    _check(libc.capset(ctypes.byref(header), data), "capabilities: capset(none)")
    with open("/proc/self/status") as f:
        eff = next(line.split()[1] for line in f if line.startswith("CapEff:"))
    if int(eff, 16):
        raise JailError(f"capabilities: still effective after the drop: {eff}")
    ctypes.set_errno(0)  # the drops past the kernel's last capability left EINVAL behind


def _mounts(libc: ctypes.CDLL, spec: JailSpec) -> None:
    _mount(libc, "none", "/", None, MS_REC | MS_PRIVATE, "")
    _read_only_everywhere(libc)
    _mount(libc, "proc", "/proc", "proc", MS_NOSUID | MS_NODEV | MS_NOEXEC, "")
    tmp = f"size={spec.tmp_mb}m,mode=1777"
    # Folders of the submission under /tmp stay visible: held open across the new tmpfs, then
    # bound (read-only) at their old paths.
    kept = [(p, os.open(p, os.O_PATH)) for p in spec.keep if os.path.isdir(p)]
    _mount(libc, "tmpfs", "/tmp", "tmpfs", MS_NOSUID | MS_NODEV, tmp)
    for path, fd in kept:
        os.makedirs(path, exist_ok=True)
        _mount(libc, f"/proc/self/fd/{fd}", path, None, MS_BIND | MS_REC, "")
        _mount(libc, "none", path, None, MS_BIND | MS_REMOUNT | MS_RDONLY | MS_NOSUID | MS_REC, "")
        os.close(fd)
    if os.path.isdir("/dev/shm"):
        _mount(libc, "tmpfs", "/dev/shm", "tmpfs", MS_NOSUID | MS_NODEV | MS_NOEXEC, tmp)
    for path in spec.hide:
        if os.path.isdir(path):
            _mount(libc, "tmpfs", path, "tmpfs", MS_RDONLY | MS_NOSUID | MS_NODEV, "size=4k")


def _landlock(spec: JailSpec) -> int:
    try:
        from landlock import FSAccess, Ruleset, landlock_abi_version
    except ImportError as e:
        raise JailError(f"landlock: the landlock package is missing: {e}") from None
    try:
        abi = landlock_abi_version()
        rules = Ruleset()
        read = FSAccess.READ_FILE | FSAccess.READ_DIR | FSAccess.EXECUTE
        files = FSAccess.READ_FILE | FSAccess.EXECUTE
        for path in dict.fromkeys(spec.read):
            if os.path.isdir(path):
                rules.allow(path, rules=read)
            elif os.path.exists(path):
                rules.allow(path, rules=files)
        rules.allow("/tmp", rules=FSAccess.all())
        if os.path.isdir("/dev/shm"):
            rules.allow("/dev/shm", rules=FSAccess.all() & ~FSAccess.EXECUTE)
        dev = FSAccess.READ_FILE | FSAccess.WRITE_FILE
        for path in ("/dev/null", "/dev/zero", "/dev/urandom", "/dev/random"):
            if os.path.exists(path):
                rules.allow(path, rules=dev)
        rules.allow("/proc", rules=FSAccess.READ_FILE | FSAccess.READ_DIR)
        rules.apply()  # sets no_new_privs too
    except Exception as e:
        raise JailError(f"landlock: {e!r}") from None
    return int(abi)


def _limits(spec: JailSpec) -> None:
    mem = spec.memory_mb * 1024 * 1024
    for res, value in (
        (resource.RLIMIT_AS, mem),
        (resource.RLIMIT_FSIZE, spec.tmp_mb * 1024 * 1024),
        (resource.RLIMIT_NOFILE, 256),
        (resource.RLIMIT_CPU, spec.cpu_seconds),
        (resource.RLIMIT_CORE, 0),
        # Counted in the policy's own user namespace (kernel 5.14 on): threads included.
        (resource.RLIMIT_NPROC, spec.max_threads),
        # Queued signals and POSIX message queues count against the scorer's user.
        (resource.RLIMIT_SIGPENDING, 64),
        (resource.RLIMIT_MSGQUEUE, 0),
    ):
        try:
            resource.setrlimit(res, (value, value))
        except (ValueError, OSError) as e:
            raise JailError(f"resource limits: {res}: {e}") from None


def _seccomp() -> None:
    try:
        import pyseccomp as sc
    except (ImportError, OSError) as e:
        raise JailError(f"seccomp: the pyseccomp package or libseccomp is missing: {e}") from None
    try:
        f = sc.SyscallFilter(sc.ALLOW)
        for name in DENIED_SYSCALLS:
            try:
                f.add_rule(sc.ERRNO(errno.EPERM), name)
            except Exception:  # a syscall this architecture does not have
                continue
        f.add_rule(sc.ERRNO(errno.ENOSYS), "clone3")
        # Socket pairs of the unix family and stream type only: a datagram socket could
        # sendto() a socket file's path. The death signal stays where the jail set it.
        f.add_rule(sc.ERRNO(errno.EPERM), "socketpair", sc.Arg(0, sc.NE, AF_UNIX))
        for kind in OTHER_SOCK_TYPES:
            f.add_rule(
                sc.ERRNO(errno.EPERM), "socketpair", sc.Arg(1, sc.MASKED_EQ, SOCK_TYPE_MASK, kind)
            )
        f.add_rule(sc.ERRNO(errno.EPERM), "prctl", sc.Arg(0, sc.EQ, PR_SET_PDEATHSIG_ARG))
        # clone without CLONE_THREAD makes a process: denied; threads are allowed.
        f.add_rule(sc.ERRNO(errno.EPERM), "clone", sc.Arg(0, sc.MASKED_EQ, CLONE_THREAD, 0))
        f.load()
    except Exception as e:
        raise JailError(f"seccomp: {e!r}") from None


def _die_with(libc: ctypes.CDLL) -> None:
    libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)


def die_with_parent() -> None:
    """SIGKILL this process when its parent (the scorer's worker) ends, also without the
    sandbox: a policy paused between chunks would otherwise outlive a worker that died."""
    _die_with(_libc())


def enter(spec: JailSpec) -> dict[str, object]:
    """Enter every layer; returns (in the jailed child only) what is in force.

    Raises :class:`JailError` before anything of the submission runs if a layer fails.
    """
    libc = _libc()
    _die_with(libc)  # the scorer kills this process: everything below dies with it
    try:  # before any layer: finding libseccomp runs ldconfig
        import landlock  # noqa: F401
        import pyseccomp  # noqa: F401
    except (ImportError, OSError, RuntimeError) as e:
        raise JailError(f"the landlock and pyseccomp packages, and libseccomp: {e}") from None
    _namespaces(libc)
    pid = os.fork()
    if pid:  # outside the new PID namespace: wait for the tree, then go
        code = 1
        try:
            code = os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1])
        finally:
            os._exit(code if code >= 0 else 128 - code)
    _die_with(libc)  # PID 1 dies with its parent, and the kernel then kills the tree
    _mounts(libc, spec)
    _drop_capabilities(libc)
    abi = _landlock(spec)
    _limits(spec)
    libc.prctl(PR_SET_DUMPABLE, 0, 0, 0, 0)  # no /proc/<pid>/mem, no core
    _seccomp()
    return {
        "sandbox": True,
        "layers": [
            "user, pid, mount, network, ipc and uts namespaces",
            f"uid {INSIDE_UID} inside the user namespace, no capabilities outside it",
            "every inherited mount read-only; fresh /proc, private /tmp and /dev/shm; scorer "
            "modules and data hidden",
            "no capabilities (effective, permitted, bounding, ambient)",
            f"landlock (ABI {abi}): read-only runtime, packages and submission; write /tmp only",
            f"rlimits: address space {spec.memory_mb} MiB, file size {spec.tmp_mb} MiB, "
            f"256 files, {spec.max_threads} threads, CPU {spec.cpu_seconds} s, 64 queued "
            "signals, no message queues, no core",
            "no_new_privs, not dumpable",
            "seccomp: no ptrace, process_vm_*, fork or exec (threads only), mount (old and new "
            "API), namespaces, setsid/setpgid, death-signal change, memfd, SysV shm, new "
            "sockets and connect (unix stream pairs only), inotify/fanotify, mq_open, bpf, "
            "keyrings, perf, io_uring, userfaultfd",
        ],
        "python": sys.version.split()[0],
    }
