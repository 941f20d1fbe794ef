"""manipulation: the library of a course in full-stack robot manipulation, on Drake.

Rooms: `models` (every model the station loads, authored here), `station` (scenario data to the
ManipulationStation diagram, simulated or over LCM), `perception`, `planning`, and `integration`
(the one place that wires them all). `visualization` holds Meshcat and port-graph helpers.
"""
