"""The CAN bus load of the driver's cyclic traffic (pure: numbers in, a fraction out).

One formula, checked by :func:`drivers.epos2.config.timing_problem` (against ``max_bus_load``) for
the service configuration before anything starts, and for :class:`~drivers.epos2.Epos2Axes`
when it is built outside the service (tests, tools). Frames are counted at their worst case:
standard 11-bit identifiers with the largest number of stuff bits (Davis et al. 2007).
"""

from __future__ import annotations

from drivers.errors import DriveConfigError

#: bytes of the RxPDO1 (controlword, target velocity) and of TxPDO1/TxPDO2 (drivers.od)
RPDO_BYTES = 6
TPDO_BYTES = (6, 6)


def frame_bits(data_bytes: int) -> int:
    """Worst-case bits on the wire of one standard (11-bit) data frame, with interframe space.

    ``8n + 47 + floor((34 + 8n - 1) / 4)``: 47 bits of frame overhead and intermission plus the
    worst-case stuff bits over the stuffed region.
    """
    if not 0 <= data_bytes <= 8:
        raise DriveConfigError(f"classic CAN frames carry 0..8 bytes, not {data_bytes}")
    return 8 * data_bytes + 47 + (34 + 8 * data_bytes - 1) // 4


def bits_per_period(
    n_axes: int,
    sync_period_s: float,
    drive_heartbeat_s: float,
    *,
    rpdo_bytes: int = RPDO_BYTES,
    tpdo_bytes: tuple[int, ...] = TPDO_BYTES,
) -> float:
    """Bits of one SYNC period: one SYNC (0 B), one host heartbeat (1 B), per axis one RxPDO and
    the TxPDOs answering the SYNC, plus the drive heartbeats (1 B) every ``drive_heartbeat_s``."""
    if not (sync_period_s > 0 and n_axes >= 1):
        raise DriveConfigError(f"need sync_period_s > 0 and at least one axis, got {sync_period_s} s, {n_axes}")
    bits = float(frame_bits(0) + frame_bits(1))
    bits += n_axes * (frame_bits(rpdo_bytes) + sum(frame_bits(n) for n in tpdo_bytes))
    if drive_heartbeat_s > 0:
        bits += n_axes * frame_bits(1) * sync_period_s / drive_heartbeat_s
    return bits


def cyclic_bus_load(n_axes: int, sync_period_s: float, bitrate: int, drive_heartbeat_s: float) -> float:
    """The driver's cyclic bus load as a fraction of ``bitrate`` (:func:`bits_per_period` over the
    bits one period holds)."""
    if not bitrate > 0:
        raise DriveConfigError(f"bitrate must be > 0, got {bitrate}")
    return bits_per_period(n_axes, sync_period_s, drive_heartbeat_s) / (bitrate * sync_period_s)
