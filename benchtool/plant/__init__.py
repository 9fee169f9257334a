"""The far side of the wire: simulated board, stands, battery, scale emulators, replay, faults.

Never imports benchtool.devices: the plant must be tellable from hardware only by its answers."""
