"""What benchtool ships for a real flight board: the on-board Lua script for stock ArduPilot.

Modules: script (the Lua source rendered from the board contract, its .parm defaults and the names,
table key and heap it needs). Nothing here talks to a board; importing it has no side effects.
"""
