"""Shared test set-up: one torch thread (a busy 2-core machine slows badly with two)."""

import torch

torch.set_num_threads(1)
