"""What both ends of a wire agree on, and nothing else: the board contract (parameter names, units,
event-message layout) and the scale protocols' grammar.

The host side (`benchtool.devices`, `benchtool.records`, `benchtool.analysis`) and the far side
(`benchtool.plant`) both import from here, never from each other.
"""
