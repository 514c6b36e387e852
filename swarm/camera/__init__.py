"""The overhead camera, shared by the simulator and the tracker: its geometry
(:mod:`~swarm.camera.model`), frames on the bus (:mod:`~swarm.camera.frames`) and the synthetic
camera that renders the arena (:mod:`~swarm.camera.synthetic`). It imports neither side.
"""
