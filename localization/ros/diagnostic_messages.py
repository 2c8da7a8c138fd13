"""The filter's status (:class:`~localization.diagnostic_status.FilterStatus`) as a ``diagnostic_msgs/DiagnosticArray``.

One ``DiagnosticStatus`` per array, as a ``diagnostic_updater`` task publishes it on ``/diagnostics``: the level
as its byte, the message, the node's name as ``hardware_id`` and the figures as ``KeyValue`` strings, which
rqt_robot_monitor, Foxglove's diagnostics panels and ``diagnostic_aggregator`` show.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

if TYPE_CHECKING:
    from builtin_interfaces.msg import Time

    from localization.diagnostic_status import FilterStatus


def diagnostic_array(status: FilterStatus, stamp: Time, name: str, hardware_id: str) -> DiagnosticArray:
    """A DiagnosticArray holding one DiagnosticStatus.

    Parameters
    ----------
    status : FilterStatus
        Level, message and key/values.
    stamp : builtin_interfaces.msg.Time
        The array's header stamp (the node's clock: diagnostics describe now, not a scan).
    name : str
        The status's name, e.g. ``"particle_filter: localization"``.
    hardware_id : str
        What the status is about: the node's name.

    Returns
    -------
    diagnostic_msgs.msg.DiagnosticArray
    """
    array = DiagnosticArray()
    array.header.stamp = stamp
    array.status = [
        DiagnosticStatus(
            level=bytes([int(status.level)]),
            name=name,
            message=status.message,
            hardware_id=hardware_id,
            values=[KeyValue(key=key, value=value) for key, value in status.values],
        )
    ]
    return array
