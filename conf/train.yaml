# lfnet-train: train a residual network on warped light fields (docs/training.md)
#   lfnet-train experiment=head_angular_edsr data.root=data/small/head
#   lfnet-train experiment=head_ours debug=fdr data.root=DIR          # one fast_dev_run on the CPU
# Groups mirror the code: data -> lfnet.learn.datamodule.LightFieldDataModule, model -> lfnet.learn.module.LightFieldModule
# (its network under model.net), optim -> model.optimizer/scheduler, trainer -> lightning.pytorch.Trainer.
defaults:
  - data: default
  - model: angular_edsr
  - optim: adam               # measured to learn on a small budget (docs/training.md); optim=sgd: the paper's recipe
  - trainer: cpu              # cpu | gpu | ddp (multi-GPU / multi-node)
  - callbacks: default        # best checkpoint per validation split, last.ckpt, learning rate
  - logger: csv               # csv | tensorboard (needs the tensorboard package) | null
  - _self_
  - experiment: null          # conf/experiment/*.yaml: the deltas of one study
  - debug: null               # fdr | overfit | cpu

out: null                     # output folder (default: the Hydra run folder): checkpoints/, csv/, config.yaml
seed: 0                       # lightning.seed_everything(seed, workers=True); null: no seeding. Several seeds:
                              # seed=1 out=runs/NAME_s1 ... (docs/training.md: seeds and spread)
ckpt_path: null               # resume from this checkpoint (a path, or "last": out/checkpoints/last.ckpt)
resume: null                  # the same as ckpt_path
matmul_precision: null        # e.g. high: TF32 matmuls on Ampere+ GPUs

hydra:
  run:
    dir: ${lfnet_or:${out},outputs/train/${now:%Y-%m-%d}/${now:%H-%M-%S}}
  job:
    name: train
    chdir: false
