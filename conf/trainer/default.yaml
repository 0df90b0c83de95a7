# lightning.pytorch.Trainer; the other trainer options start from this one
_target_: lightning.pytorch.Trainer
default_root_dir: ${out}
accelerator: cpu
devices: 1
num_nodes: 1
precision: 32-true            # mixed precision on GPUs: 16-mixed or bf16-mixed
min_epochs: 1
max_epochs: 100
max_steps: -1
max_time: null                # e.g. "00:00:15:00" (DD:HH:MM:SS) stops cleanly, with a last.ckpt
gradient_clip_val: 0.4        # the paper: gradient norm clipped at 0.4
gradient_clip_algorithm: norm
limit_train_batches: null     # an int (batches) or a float (share of the epoch); null: all
limit_val_batches: null
check_val_every_n_epoch: 1
val_check_interval: null
num_sanity_val_steps: 1
log_every_n_steps: 10
accumulate_grad_batches: 1
deterministic: false
benchmark: false
enable_progress_bar: true
fast_dev_run: false
overfit_batches: 0.0
