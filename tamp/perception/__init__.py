"""Perception: the bin and the conveyor rendered by Drake depth cameras in the cell's world
frame (``scene.PerceptionScene``, the entry point), depth -> heightmap in bin cells
(``heightmap``), a seeded depth noise model (``noise``), an arriving carton's size and pose
from the conveyor camera (``carton``), and each packed carton's pose from the ceiling camera
with the re-registration of the ones that settled off their belief (``state_estimation``)."""
