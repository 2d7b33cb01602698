# Hand-written Live Link Face fixture: one 30 Hz take on a 60 fps timecode.
format: arkit
timecode_fps: 60
