"""The exit statuses of the rig's executables: one table, which ``--help``, the docs and the
tests read."""

from __future__ import annotations

import enum


class ExitStatus(enum.IntEnum):
    """How a run of a node or tool ended (the process exit status)."""

    OK = 0
    """Done: every trial ok, or the tool did what it was asked."""
    CHECKS_FAILED = 1
    """check_driver: the driver broke a check of the contract (the failed checks are named)."""
    USAGE = 2
    """Bad parameters, files or design, a results folder that holds another experiment or is
    locked by a running one, or a graph that holds more than one rig."""
    PEER_LOST = 3
    """A peer (plant, driver, controller) did not answer or did not come back in time."""
    FAILED_TRIALS = 4
    """Done, but some trials failed (they are run again on the next run)."""
    ANALYSIS_FAILED = 5
    """The trials are done but the analysis could not be written."""
    RESULTS_UNWRITABLE = 6
    """The results folder is full or cannot be written; the trials finished before are kept."""
    INTERRUPTED = 130
    """Stopped by SIGINT or SIGTERM (128 + SIGINT, as a shell reports it)."""

    @property
    def meaning(self) -> str:
        """One line on what the status means (the member's docstring, first sentence)."""
        return _MEANINGS[self]


_MEANINGS = {
    ExitStatus.OK: 'done',
    ExitStatus.CHECKS_FAILED: 'a check failed',
    ExitStatus.USAGE: 'bad parameters, files or design, or a results folder or graph in use',
    ExitStatus.PEER_LOST: 'a peer was lost',
    ExitStatus.FAILED_TRIALS: 'done with failed trials',
    ExitStatus.ANALYSIS_FAILED: 'the analysis failed',
    ExitStatus.RESULTS_UNWRITABLE: 'the results folder is full or not writable',
    ExitStatus.INTERRUPTED: 'interrupted',
}


def describe(statuses) -> str:
    """'0 done, 2 ..., 130 interrupted' for ``statuses`` (ExitStatus members), for ``--help``."""
    return ', '.join(f'{int(s)} {s.meaning}' for s in statuses)
