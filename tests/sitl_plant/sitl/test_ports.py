"""The loopback UDP ports the SITL rig hands to its child processes (``procs.PortPicker``).

A demo picks a port, starts a child, and the child binds it seconds later. Meanwhile every
socket on the machine that binds port 0 takes a random ephemeral port, and another demo or
test worker picks ports too: a port both hold makes the later bind fail (UDP links do not
share ports) or, for a bind to 0.0.0.0 elsewhere, splits the datagrams."""

from __future__ import annotations

import random
import socket
import subprocess
import sys
import textwrap

import pytest

from sitl_plant.sitl.procs import PORT_BAND, PortPicker, ephemeral_ports, free_udp_port


def test_picked_ports_lie_outside_the_ephemeral_range_and_in_the_band():
    ephemeral = ephemeral_ports()
    ports = [free_udp_port() for _ in range(50)]
    assert all(PORT_BAND[0] <= p < PORT_BAND[1] and p not in ephemeral for p in ports)
    assert len(set(ports)) == len(ports)  # reserved: the same process never gets one twice


def test_binds_to_port_0_never_take_a_picked_port():
    """50 picks, then 3,000 sockets bound to port 0 held at once, as a busy test session's
    links are. Picked from the ephemeral range (bind to 0, close), about 5 of them would be
    taken here."""
    picked = {free_udp_port() for _ in range(50)}
    held = []
    try:
        for _ in range(3000):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            held.append(s)
            s.bind(("127.0.0.1", 0))
        taken = picked & {s.getsockname()[1] for s in held}
    finally:
        for s in held:
            s.close()
    assert not taken


def _udp_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        try:
            probe.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def test_a_port_in_use_is_never_handed_out():
    """A band of four ports just below :data:`PORT_BAND`, where no other picker of this suite
    (they keep to the band) and no bind to port 0 (the ephemeral range lies above) goes; inside
    the band a worker beside this one could hold the one port left free. Three are held here,
    the fourth must be the one handed out."""
    lo = next(p for p in range(PORT_BAND[0] - 4, 10000, -4) if all(_udp_free(q) for q in range(p, p + 4)))
    band = (lo, lo + 4)
    assert not set(range(*band)) & set(ephemeral_ports())
    busy = []
    try:
        for port in range(band[0], band[1] - 1):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            busy.append(s)
            s.bind(("127.0.0.1", port))
        free = band[1] - 1
        with PortPicker(random.Random(1), band=band) as picker:
            assert picker.udp_port() == free
            with pytest.raises(OSError, match="no free UDP port"):
                picker.udp_port()  # the free one is reserved now, the others in use
    finally:
        for s in busy:
            s.close()


PICK_IN_CHILD = textwrap.dedent(
    """
    import random, sys
    from sitl_plant.sitl.procs import PortPicker
    with PortPicker(random.Random(7)) as picker:
        print(" ".join(str(picker.udp_port()) for _ in range(20)), flush=True)
        sys.stdin.read()  # keeps its reservations until the parent is done
    """
)


def test_two_processes_picking_the_same_sequence_get_different_ports():
    """Both pickers draw the same random sequence (seed 7): without the reservation among
    pickers they would hand out the same 20 ports."""
    child = subprocess.Popen(
        [sys.executable, "-c", PICK_IN_CHILD], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
    )
    try:
        assert child.stdout is not None
        theirs = {int(p) for p in child.stdout.readline().split()}
        with PortPicker(random.Random(7)) as picker:
            mine = {picker.udp_port() for _ in range(20)}
    finally:
        child.communicate("")
    assert len(theirs) == 20 and len(mine) == 20
    assert not mine & theirs
