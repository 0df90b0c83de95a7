# data-parallel training over several GPUs and nodes (docs/training.md):
#   lfnet-train trainer=ddp trainer.devices=4                                   # one node, 4 GPUs
#   srun lfnet-train trainer=ddp trainer.devices=4 trainer.num_nodes=2 out=...   # SLURM, 2 nodes
#   torchrun --nnodes=2 --nproc-per-node=4 ... -m lfnet.cli.train trainer=ddp trainer.devices=4 trainer.num_nodes=2
# batch sizes are per process; the sampler shards the light fields across processes
defaults:
  - default
accelerator: gpu
devices: auto
num_nodes: 1
strategy:
  _target_: lightning.pytorch.strategies.DDPStrategy
  find_unused_parameters: false
sync_batchnorm: true          # C3D has batch norm
use_distributed_sampler: true
