"""Faster implementations of sac.py's update: the same update, the same noise draws, results
equal to float32 rounding (tests/test_sac.py, tests/test_sac_kernel.py).

    adam.py     FusedAdam: Adam as one fused kernel per step (the optimizer of every kernel)
    manual.py   hand-written backward passes under torch.no_grad(), no autograd graph
                (update_kernel "manual"; "auto" off the CPU)
    kernel.py   the whole update as compiled C, csrc/sac_update.c (update_kernel "compiled";
                "auto" on a CPU where it applies)
    choice.py   which of them runs for SACConfig.update_kernel

sac.py's autograd update stays the reference; nothing here imports sac.py.
"""
