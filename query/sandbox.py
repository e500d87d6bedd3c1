"""The engine-level network block: after :func:`block_network`, this process and every process it
starts can no longer open an IP socket, so nothing a query says can make pyoxigraph reach the
network.

Why an OS-level block: pyoxigraph's Python API has no switch to turn federation off (the
wheel's ``SERVICE`` and ``LOAD`` fetch any URL themselves), and deciding from the query text
what the engine will do is exactly the differential that was exploited (a text reading that
differs from pyoxigraph's). A seccomp filter makes ``socket(AF_INET | AF_INET6, ...)`` fail with
``EACCES`` whatever the engine parsed, DNS lookups included (they need a UDP socket).
``io_uring_setup`` is refused too, because io_uring can create sockets without the ``socket``
system call. Unix sockets, pipes, and sockets that are already open (the listening socket,
accepted connections) keep working. The filter is inherited by children and cannot be
removed.

The filter is built with libseccomp (``pyseccomp``, ctypes), which also handles the
architecture checks (a system call made through another ABI kills the process).
"""

from __future__ import annotations

import errno
import socket

from bimloc.core.errors import BimlocError


class SandboxError(BimlocError):
    """The network block could not be installed: the caller must not serve user queries."""


def block_network() -> None:
    """Deny new IP sockets (and io_uring) to this process and its future children; verify it.

    Raises
    ------
    SandboxError
        If libseccomp or ``pyseccomp`` is missing, the kernel refuses the filter, or an IP
        socket can still be made afterwards.
    """
    try:
        import pyseccomp as sc
    except (ImportError, OSError) as exc:  # OSError: libseccomp.so.2 not found by ctypes
        raise SandboxError(
            f"cannot block network access for queries: pyseccomp/libseccomp unavailable ({exc})"
        ) from None
    try:
        f = sc.SyscallFilter(defaction=sc.ALLOW)
        for family in (socket.AF_INET, socket.AF_INET6):
            f.add_rule(sc.ERRNO(errno.EACCES), "socket", sc.Arg(0, sc.EQ, family))
        f.add_rule(sc.ERRNO(errno.ENOSYS), "io_uring_setup")
        f.load()
    except Exception as exc:  # the wrapper raises plain RuntimeError/OSError/ValueError
        raise SandboxError(
            f"cannot block network access for queries: seccomp filter refused ({exc})"
        ) from None
    if not network_blocked():
        raise SandboxError("cannot block network access for queries: an IP socket could still be opened")


def network_blocked() -> bool:
    """True when this process can open neither an IPv4 nor an IPv6 socket."""
    for family in (socket.AF_INET, socket.AF_INET6):
        try:
            s = socket.socket(family, socket.SOCK_STREAM)
        except PermissionError:
            continue
        except OSError as exc:
            if exc.errno in (errno.EAFNOSUPPORT, errno.EACCES):  # no IPv6 on this host, or denied
                continue
            return False
        s.close()
        return False
    return True
