"""The contract's parameters, as every node that drives or commands the valve declares them."""

from __future__ import annotations

from pneu_contract.contract import PAPER_VALVE, ValveRange
from pneu_runtime.params import Param


def valve_params(what: str) -> list[Param]:
    """The three voltages of a valve's range as read-only parameters (default: the paper's
    0-5 V valve, 2.5 V centre); ``what`` starts each description."""
    paper = PAPER_VALVE
    return [Param('valve_min_voltage', paper.minimum,
                  f'{what} that opens chamber 2 to supply fully', -50.0, 50.0, read_only=True,
                  unit='V'),
            Param('valve_centre_voltage', paper.centre,
                  f'{what} that closes both paths', -50.0, 50.0, read_only=True, unit='V'),
            Param('valve_max_voltage', paper.maximum,
                  f'{what} that opens chamber 1 to supply fully', -50.0, 50.0, read_only=True,
                  unit='V')]


def valve_range(values: dict) -> ValveRange:
    """The ValveRange of declared ``valve_params`` values (ValueError if inconsistent)."""
    return ValveRange(values['valve_min_voltage'], values['valve_centre_voltage'],
                      values['valve_max_voltage'])

