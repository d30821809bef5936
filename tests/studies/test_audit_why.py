"""The audit's Why: how it says what a controller's law did (ecpid.studies.audit.why)."""

from __future__ import annotations

import pytest

from ecpid.studies.audit.why import law_phrase


@pytest.mark.parametrize("reason, said", [
    ("loop 'pan': controller output is not finite (nan)", "its output overflowed at 0.1 s"),
    ("loop 'pan': controller update raised RuntimeError: boom", "it stopped at 0.1 s (loop 'pan': controller "
                                                               "update raised RuntimeError: boom)"),
])
def test_why_says_how_a_run_that_is_no_lti_system_ended(reason, said):
    """An overflow reads as one; a controller that raised was called overflowed too."""
    entry = {"lti": False, "laws": {"pan": {"law": "user class"}},
             "gains": {"diverged": True, "diverged_at": 0.1, "reason": reason, "loops": {}}}
    assert law_phrase(entry).endswith(said)
