"""``ros2 run pneu_bringup emulated_rig``: the plant emulator and the fuzzy PD controller
composed in one process (ROS's component pattern, by hand: rclpy has no component container).

The two nodes are the same as ``ros2 run pneu_plant plant`` and ``ros2 run pneu_fuzzy_controller
controller`` start, with the same names, parameters, services and topics: the experiment, a
recorder or ``ros2 topic`` see the same graph. What changes is the transport between them and
the loop: one ``StreamLoop`` serves both nodes, in the plant's loop (``plant_node.run``), and
Fast DDS hands the state to the controller and the command to the plant within the process, in
the publishing call: the plant takes the answer right after it published the state
(``StreamLoop.take_local``), with no wake-up and no wait set between. A tick costs one wake-up
of one process instead of the wake-ups and middleware threads of two (bench/README.md, "The
floor of the topology": the largest lever on the CPU per tick). The streams stay on the wire for
everyone else: the recorder records the same bytes.

A physical rig cannot be composed (its driver is a process of its own): there the controller
runs alone. The process follows the plant's ``realtime_priority`` and ``cpu``; the controller's
must be the same (a plain ``-p`` gives both). A controller fault takes the plant with it: the
experiment then finds both gone and fails the trial, as it does for a dead plant.
"""

from __future__ import annotations

from pneu_fuzzy_controller import controller_node
from pneu_fuzzy_controller.controller_node import ControllerNode
from pneu_plant import plant_node
from pneu_plant.plant_node import PlantNode
from pneu_runtime.loop import StreamLoop
from pneu_runtime.params import StartupError
from pneu_runtime.program import NodeProgram

PROGRAM = NodeProgram(
    executable='pneu_bringup emulated_rig', node_name='emulated_rig',
    summary=__doc__.split('\n\n')[0].replace('``', ''), params=(),
    nodes={program.node_name: program.params
           for program in (plant_node.PROGRAM, controller_node.PROGRAM)},
    examples=('ros2 run pneu_bringup emulated_rig --ros-args -p clock_mode:=realtime '
              '-p realtime_priority:=10',
              'ros2 run pneu_bringup emulated_rig --ros-args --params-file '
              'src/pneu_plant/config/default.yaml -p controller:error_gain:=50.0'))


class EmulatedRig:
    """The plant and the controller of one process (``plant``, ``controller``)."""

    def __init__(self):
        # The controller first: it publishes nothing until a state comes, so a bad parameter
        # of either node stops the process before the plant (which activates itself) ticks.
        self.controller = ControllerNode()
        try:
            self.plant = PlantNode()
        except BaseException:
            self.controller.destroy_node()
            raise
        if self.controller.scheduling != self.plant.scheduling:
            self.destroy_node()
            raise StartupError(
                f'realtime_priority, cpu = {self.controller.scheduling} for the controller, '
                f'{self.plant.scheduling} for the plant: one process has one scheduling '
                '(give both the same, e.g. with a plain -p)')

    def make_loop(self) -> StreamLoop:
        """One loop for both nodes. The controller's states come first: the plant's take right
        after its publish (``StreamLoop.take_local``) meets the state, the controller answers,
        and the same pass meets the answer."""
        streams = [self.controller.state_subscription, *plant_node.direct_streams(self.plant)]
        return StreamLoop(self.plant, streams, others=[self.controller])

    def destroy_node(self) -> None:
        """Destroy both nodes (``NodeProgram.main`` calls this at the end)."""
        self.controller.destroy_node()
        self.plant.destroy_node()


def run(rig: EmulatedRig) -> int:
    """The plant's loop (realtime or lockstep), serving the controller too."""
    return plant_node.run(rig.plant, rig.make_loop())


def main(args=None):
    return PROGRAM.main(EmulatedRig, args, run)


if __name__ == '__main__':
    raise SystemExit(main())
