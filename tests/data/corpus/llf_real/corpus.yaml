# Hand-written Live Link Face takes with what real iPhone exports contain (see tests/data/llf/README.md):
# take1: tracking-loss run in a pause (split into take1#1, take1#2), 1.04 weights, a duplicated row,
#        a dropped frame inside a word (interpolated), a timecode wrap at the second.
# take2: the same tracking-loss run inside the word "world": it cannot be split, so the take is invalid.
format: arkit
timecode_fps: 60
