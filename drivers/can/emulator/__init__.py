"""Emulated CAN nodes of the rig: CiA 402 drives and sensor nodes in front of the simulated world.

Each node is a plain object driven by its owner (the device emulator): `on_frame` for
every received frame, `tick` for its timers, frames out through a `send` callable. No
node has a thread or a clock of its own. Dataflow position: the world, behind the bus.
"""
