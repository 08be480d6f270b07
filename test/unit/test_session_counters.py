"""The serial session's link counters over reconnects: nothing a dropped port counted is lost."""

from __future__ import annotations

from pulsatile_pump.protocol.link import LinkCounters
from pulsatile_pump.protocol.session import add_counts


def _port(tx: int, crc_errors: int, nacks: dict[str, int]) -> dict[str, object]:
    counters = LinkCounters(tx_frames=tx, retransmits=1)
    counters.rx_errors["crc"] += crc_errors
    counters.nacks.update(nacks)
    return counters.as_dict()


def test_previous_ports_keep_the_per_kind_errors_as_well_as_the_plain_counts():
    totals: dict[str, object] = {}
    add_counts(totals, _port(10, 3, {"bad_length": 1}))
    add_counts(totals, _port(5, 2, {"bad_length": 2, "busy": 4}))
    assert totals["tx_frames"] == 15 and totals["retransmits"] == 2
    assert totals["rx_errors"] == {"crc": 5}
    assert totals["nacks"] == {"bad_length": 3, "busy": 4}
    assert totals["device_seq_gaps"] == 0
