"""Lost-message accounting: losses before a topic's first message (samples published before
the recorder matched the publisher) are kept apart from gaps in the recording."""

from __future__ import annotations

from pliant_bag.losses import LossLedger


def test_a_loss_before_the_first_message_is_a_join_loss() -> None:
    ledger = LossLedger()
    ledger.lost("/a", 9)  # the event handled before the first sample of the same wait
    for seq in range(27, 37):
        ledger.message("/a", seq)
    assert ledger.as_dict()["/a"] == {"recorded": 10, "lost": 0, "lost_before_first": 9}
    assert ledger.totals() == (10, 0, 9)


def test_a_loss_after_the_first_message_within_its_sequence_number_is_a_join_loss() -> None:
    ledger = LossLedger()
    ledger.message("/a", 27)
    ledger.lost("/a", 20)
    ledger.lost("/a", 6)  # 26 samples came before #27: still room
    ledger.lost("/a", 1)  # the 27th is more than came before the first message
    assert ledger.as_dict()["/a"] == {"recorded": 1, "lost": 1, "lost_before_first": 26}


def test_a_gap_in_the_recording_is_a_loss() -> None:
    ledger = LossLedger()
    ledger.message("/a", 1)
    ledger.lost("/a", 1)  # the first sample was #1: nothing came before it
    ledger.message("/a", 3)
    ledger.lost("/a", 4)
    ledger.lost("/b", 0)
    assert ledger.as_dict() == {"/a": {"recorded": 2, "lost": 5, "lost_before_first": 0}}
    assert ledger.totals() == (2, 5, 0)


def test_without_sequence_numbers_only_losses_before_any_message_are_join_losses() -> None:
    ledger = LossLedger()
    ledger.lost("/a", 2)
    ledger.message("/a")
    ledger.lost("/a", 3)
    assert ledger.as_dict()["/a"] == {"recorded": 1, "lost": 3, "lost_before_first": 2}
