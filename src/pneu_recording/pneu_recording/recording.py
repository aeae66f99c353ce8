"""Transitional: ``from pneu_recording import recording`` until every importer reads
``import pneu_recording as recording``; removed then."""

from pneu_recording import *  # noqa: F403
