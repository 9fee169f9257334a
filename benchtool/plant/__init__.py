"""The far side of the wire: simulated board, stands, battery, scale emulators, replay, faults.

Never imports benchtool.devices: the plant must be tellable from hardware only by its answers.

Modules: server (the event loop and assembly), board and commands (MAVLink board), onboard (the model's
controller and rule on the board), physics and truth (stand, motors, battery, thrust stand), link
(TCP/UDP/pty transports), sched (board-time scheduler), faults, replay, record, launcher (start it as a
subprocess from tests and tools), contract_doc (generates docs/board-contract.md), scale_emulator.
"""
