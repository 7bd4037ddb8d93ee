"""Agents agree on one time for an operator's hold or resume (``ClockChangeAgreement``), and
their proposals travel as validated payloads."""

from __future__ import annotations

import pytest

from ftf_offboard.bus.agent import ClockChangeAgreement
from ftf_offboard.bus.payloads import ClockChangePayload, PayloadError, decode_clock_change, encode_clock_change

TOPIC = "ftf/lab/agents/uav1/clock"


def test_every_agent_takes_the_earliest_proposal_whenever_it_heard_the_command() -> None:
    """Three agents hear the operator 0.02, 0.05 and 0.30 s apart; each hears the others'
    proposals a little later. All apply the hold at the first agent's proposal."""
    heard_at = {"a": 10.00, "b": 10.02, "c": 10.30}
    agents = {name: ClockChangeAgreement(lead_s=0.5) for name in heard_at}
    proposals = {name: agents[name].operator_command("hold", t) for name, t in heard_at.items()}
    assert all(p == pytest.approx(heard_at[n] + 0.5) for n, p in proposals.items())
    for name, agreement in agents.items():
        for other, proposal in proposals.items():
            if other != name:
                assert agreement.propose("hold", proposal) is False  # the same command
    for agreement in agents.values():
        assert agreement.due(10.49) == []
        assert agreement.due(10.60) == [("hold", pytest.approx(10.5))]
        assert agreement.due(11.0) == []  # returned once


def test_a_proposal_heard_before_the_command_is_adopted_and_the_late_command_is_a_copy() -> None:
    agreement = ClockChangeAgreement(lead_s=0.5)
    assert agreement.propose("hold", 20.5) is True
    assert agreement.operator_command("hold", 20.1) is None
    assert agreement.due(20.5) == [("hold", 20.5)]


def test_hold_then_resume_are_two_changes_in_order() -> None:
    agreement = ClockChangeAgreement(lead_s=0.5)
    agreement.operator_command("hold", 5.0)
    agreement.operator_command("resume", 5.2)
    assert agreement.due(6.0) == [("hold", 5.5), ("resume", pytest.approx(5.7))]
    assert agreement.operator_command("hold", 9.0) == pytest.approx(9.5)  # a later hold is a new one


def test_clock_change_payload_round_trip_and_refusals() -> None:
    change = ClockChangePayload("uav1", "resume", 12.345678)
    assert decode_clock_change(TOPIC, encode_clock_change(change)) == change
    with pytest.raises(PayloadError, match="field 'command' must be one of hold, resume"):
        decode_clock_change(TOPIC, b'{"name": "uav1", "command": "land", "t": 1.0}')
    with pytest.raises(PayloadError, match="unknown field"):
        decode_clock_change(TOPIC, b'{"name": "uav1", "command": "hold", "t": 1.0, "x": 2}')
    with pytest.raises(PayloadError, match=TOPIC):
        decode_clock_change(TOPIC, b'{"name": "uav1", "command": "hold"}')
