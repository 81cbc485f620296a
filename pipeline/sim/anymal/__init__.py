"""ANYmal whole-body validation of map-selected gaits in PyBullet (issue 13, item 4)."""
