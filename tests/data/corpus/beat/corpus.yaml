# Hand-written BEAT-style take: 30 frames at 60 fps, 51 alphabetical weights per frame (no tongueOut),
# jawOpen = t / 100 and eyeBlinkLeft = 0.25, with a words-only TextGrid ("bad" from 0.1 s to 0.4 s).
format: beat
fps: 60
