"""ANYmal whole-body validation of map-selected gaits in PyBullet."""
