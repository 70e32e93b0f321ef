"""The controller's lockstep responder (ROS layer): one force per simulated step.

A thread of its own takes each sensor message as it arrives, in order, from the polled
subscriptions (one rcl wait set, ``polling.Waiter``; no executor), gives them to the core
and publishes the force of each new pair, by the core's pairing rule
(``ControllerCore.answer_pair``). Time is simulated: the samples carry no receive time.
"""
from __future__ import annotations

import threading
from typing import Callable

from tmd_control.core.controller import ControllerCore
from tmd_control.ros.controller_tick import ZeroForceWarning
from tmd_control.ros.force_output import ForceOutput
from tmd_control.ros.sensor_input import SensorInput

THREAD_NAME = "tmd_control_lockstep"


class LockstepResponder:
    """Answers each displacement/velocity pair with equal stamps, while ``active``."""

    def __init__(self, core: ControllerCore, inputs: SensorInput, waiter, output: ForceOutput, warn: ZeroForceWarning,
                 on_error: Callable[[BaseException], None]):
        self.core, self.inputs, self.waiter = core, inputs, waiter
        self.output, self.warn, self.on_error = output, warn, on_error
        self.active = False  #: answering (the node's activation); pairs that arrive inactive wait
        #: one answer at a time (this thread and the activation's ``answer``), none after the final zero
        self.lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name=THREAD_NAME, daemon=True)
        self._thread.start()

    def take(self) -> bool:
        """Give the core every message waiting, in order; True if there was any."""
        return self.inputs.put_all(self.core)

    def answer(self) -> None:
        """Publish the force of the newest pair if it is a new one (the core's rule) and we are active."""
        with self.lock:
            if not self.active:
                return
            answer = self.core.answer_pair()
            if answer is None:
                return
            u, stamp, status = answer
            self.output.publish(u, stamp)  # under the lock: never after the final zero
        self.warn(status)

    def final_stamp(self) -> int | None:
        """The final zero's stamp in simulated time: just after the last step answered (None: none was)."""
        last = self.core.last_answered
        return last + 1 if last >= 0 else None

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                if self.take():
                    self.answer()
                else:
                    self.waiter.wait(0.1)
        except Exception as e:  # noqa: BLE001 - reported, never a silent death
            if not self._stop.is_set():
                self.on_error(e)

    def stop(self) -> None:
        """End the thread (before rclpy tears the wait set's entities down) and destroy the wait set."""
        if self._thread is not None:
            self._stop.set()
            self.waiter.wake()
            self._thread.join(2.0)
            self._thread = None
        if self.waiter is not None:
            self.waiter.destroy()
            self.waiter = None
