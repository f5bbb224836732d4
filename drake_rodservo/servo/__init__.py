"""The controller that runs on every station: the servo's LeafSystems and the loop's wiring.

Nothing here imports the simulated station (``sim``) or the rig's (``hw``): a station is
anything with the ports of ``servo.station``.
"""
