#!/usr/bin/python3
"""Reference values for the log-mel front end (tests/unit/modules/test_baselines.cpp).

Computes the log-mel spectrogram of a fixed two-tone signal with torchaudio's MelSpectrogram
(n_fft 400, hop 160, Hann, center, reflect, power 2, HTK mel scale, no norm, 80 bands 0..8 kHz) and
log(mel + 1e-6), and prints the values the C++ test checks. Run with Debian's interpreter:
    /usr/bin/python3 tests/reference/logmel_twin.py
"""
import math

import torch
import torchaudio

N, SR = 1600, 16000
t = torch.arange(N, dtype=torch.float64) / SR
x = (torch.sin(2 * math.pi * 440 * t) + 0.5 * torch.sin(2 * math.pi * 3000 * t)).to(torch.float32)
mel = torchaudio.transforms.MelSpectrogram(sample_rate=SR, n_fft=400, win_length=400, hop_length=160,
                                           f_min=0.0, f_max=8000.0, n_mels=80, window_fn=torch.hann_window,
                                           power=2.0, center=True, pad_mode="reflect", norm=None,
                                           mel_scale="htk")(x)
logmel = torch.log(mel + 1e-6).T  # [frames, 80]
print("frames", logmel.shape[0])
for f in (0, 3, 5, 10):
    print(f, ", ".join("%.4f" % logmel[f, b].item() for b in (0, 14, 15, 16, 55, 56, 57, 79)))
fb = torchaudio.functional.melscale_fbanks(201, 0.0, 8000.0, 80, SR, norm=None, mel_scale="htk")
print("fb_sum", "%.6f" % fb.sum().item(), "fb[5,1]", "%.6f" % fb[5, 1].item(), "fb[100,50]", "%.6f" % fb[100, 50].item())
