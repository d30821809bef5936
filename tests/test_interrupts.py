"""ecpid.interrupts: a Ctrl-C held back inside a block, then raised."""

import signal

import pytest

from ecpid.interrupts import InterruptShield


def test_a_ctrl_c_is_held_until_the_outermost_block_ends(sigint_handler):
    sigint_handler(signal.default_int_handler)
    shield = InterruptShield()
    reached = []
    with pytest.raises(KeyboardInterrupt):
        with shield:
            with shield:
                signal.raise_signal(signal.SIGINT)
                reached.append("inner")
            assert shield.pending
            reached.append("outer")
    assert reached == ["inner", "outer"] and not shield.pending
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    with shield:  # nothing held: nothing raised
        pass


def test_an_exception_goes_on_alone_and_drops_the_held_ctrl_c(sigint_handler):
    sigint_handler(signal.default_int_handler)
    shield = InterruptShield()
    with pytest.raises(ValueError):
        with shield:
            signal.raise_signal(signal.SIGINT)
            raise ValueError("the block's own error")
    with shield:  # the dropped Ctrl-C is not raised by a later block
        pass


def test_an_ignored_sigint_or_another_handler_is_left_alone(sigint_handler):
    sigint_handler(signal.SIG_IGN)
    with InterruptShield():
        signal.raise_signal(signal.SIGINT)
    assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    seen = []

    def handler(signum, frame):
        seen.append(signum)

    sigint_handler(handler)
    with InterruptShield():
        signal.raise_signal(signal.SIGINT)
    assert seen == [signal.SIGINT] and signal.getsignal(signal.SIGINT) is handler
