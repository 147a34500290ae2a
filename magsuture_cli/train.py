"""``msx train``: train the needle network on dataset.h5, cross-validated by video."""

from __future__ import annotations

import click

from magsuture_cli._common import Number

_COUNT = Number(1, integer=True)
_INDEX = Number(0, integer=True)


@click.command("train")
@click.argument("dataset", required=False, type=click.Path(dir_okay=False))
@click.option("--out", type=click.Path(file_okay=False), required=True, help="Run / model directory to write.")
@click.option("--config", "config_file", type=click.Path(dir_okay=False), default=None,
              help="YAML whose keys mirror these options (preset, epochs, batch_size, lr, folds, fold, test_videos, seed, "
                   "threads, device, amp, encoder_weights, init_from, fine_tune, max_steps, augment: {...}, loss: {...}); flags override it.")
@click.option("--preset", type=click.Choice(["paper", "fast", "tiny"]), default=None,
              help="Network configuration: paper (smp Unet mobilenet_v2), fast, tiny.  "
                   "[default: the --init-from model's (or the resumed run's), else paper]")
@click.option("--epochs", type=_COUNT, default=None, help="Epochs.  [default: 20]")
@click.option("--batch-size", type=_COUNT, default=None, help="Batch size.  [default: 4]")
@click.option("--lr", type=Number(0, 10, min_open=True), default=None, help="Learning rate.  [default: 1e-4]")
@click.option("--optimizer", type=click.Choice(["rmsprop", "adam"]), default=None, help="RMSprop (the paper's) or Adam.  [default: rmsprop]")
@click.option("--mask-bce-weight", type=Number(0, 1000), default=None,
              help="Weight of a per-pixel BCE on the mask beside the dice (config: loss.mask_bce_weight).  [default: 0, the paper's loss]")
@click.option("--max-steps", type=_COUNT, default=None, help="Stop after this many optimiser steps (time-boxed runs).")
@click.option("--folds", type=_INDEX, default=None, help="K of leave-k-out cross-validation by video (0: no test set).")
@click.option("--fold", type=_INDEX, default=None, help="Which fold is held out (0..K-1).  [default: 0]")
@click.option("--test-videos", multiple=True, help="Hold out these videos (names as in the dataset); repeatable.")
@click.option("--seed", type=Number(0, integer=True), default=None, help="Seed of shuffling, augmentation and initialisation.  [default: 0]")
@click.option("--threads", type=Number(1, 1024, integer=True), default=None, help="CPU threads for torch.")
@click.option("--device", default=None, help="auto (CUDA when present), cpu, cuda, cuda:N.  [default: auto]")
@click.option("--amp/--no-amp", default=None,
              help="Mixed precision: fp16 on CUDA, bf16 on a CPU with native bf16 (AMX or AVX512-BF16; elsewhere fp32, with a notice).")
@click.option("--encoder-weights", type=click.Path(dir_okay=False, exists=True), default=None,
              help="Local torchvision-format ImageNet MobileNetV2 state_dict to start the encoder from.")
@click.option("--init-from", default=None,
              help="Start from the weights of this model directory or model name, e.g. msx-fast-sim (fine-tuning: the "
                   "network and input size are the model's). Fresh optimiser and step count; trains the decoder and mask head, "
                   "the encoder and direction bits stay the model's (config fine_tune: all trains every weight).")
@click.option("--resume", is_flag=True, help="Continue the run in --out from its checkpoint.")
@click.option("--import-smp", "import_smp", type=click.Path(dir_okay=False, exists=True), default=None,
              help="Instead of training: convert a segmentation_models_pytorch checkpoint of Unet('mobilenet_v2') into --out.")
@click.option("--name", default=None, help="Model name in the card [default: the --out folder's name].")
def command(dataset, out, config_file, import_smp, resume, name, **flags) -> None:
    """Train the U-Net (MobileNetV2 encoder) with its classification head on DATASET.

    Dice + BCE loss, RMSprop, rotation and colour augmentation (paper Sec. III-A).
    With --folds K the videos of fold --fold are never trained on and the
    held-out metrics per category (IoU, precision, recall; bit accuracy,
    precision, recall) go into the model card. Ctrl-C saves a checkpoint;
    --resume continues it. Under torchrun, trains with DistributedDataParallel.
    """
    import json
    import os
    import shlex
    import sys

    if import_smp:
        from magsuture.nn.io import import_smp_checkpoint

        _check_out_folder(out, [import_smp])
        path = import_smp_checkpoint(import_smp, out)
        click.echo(f"wrote msx model directory {path} from {import_smp}")
        return
    if not dataset:
        raise click.UsageError("give a DATASET (dataset.h5 from msx build-masks), or --import-smp")
    from magsuture.metrics.segmentation import held_out_summary
    from magsuture.nn.train import TrainConfig, read_train_config, resolve_network, train_model

    from magsuture_cli._common import progress_bar

    values = read_train_config(config_file) if config_file else {}
    mask_bce_weight = flags.pop("mask_bce_weight")
    if mask_bce_weight is not None:
        values["loss"] = {**dict(values.get("loss") or {}), "mask_bce_weight": mask_bce_weight}
    for key, value in flags.items():
        if value is None or (key == "test_videos" and not value):
            continue
        values[key] = tuple(value) if key == "test_videos" else value
    config = resolve_network(TrainConfig.from_dict(values, source=config_file or "options"), out, resume=resume)
    _check_out_folder(out, [dataset, config_file, config.encoder_weights, config.init_from])
    import torch

    device = ("cuda" if torch.cuda.is_available() else "cpu") if config.device == "auto" else config.device
    click.echo(f"training {config.preset} on {device} ({torch.get_num_threads() if not config.threads else config.threads} threads)", err=True)
    reproduce = "msx " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    with progress_bar("train", None, unit="step") as advance:
        result = train_model(dataset, out, config, resume=resume, name=name, progress=advance, reproduce=reproduce,
                             evaluate=held_out_summary)
    if int(os.environ.get("RANK", "0")) != 0:
        return  # under torchrun, rank 0 reports
    click.echo(f"trained {result.steps} steps ({result.epochs_done} epochs, {result.images_per_s:.1f} images/s); model in {result.out_dir}")
    if result.metrics:
        overall = result.metrics.get("overall", {})
        click.echo("held-out: " + json.dumps({k: round(v, 4) if isinstance(v, float) else v for k, v in overall.items()}))
    elif not result.test_videos:
        click.echo("no held-out videos (use --folds K or --test-videos): no metrics", err=True)


def _check_out_folder(out: str, inputs: list) -> None:
    """Refuse an --out folder that is one of the inputs (the --init-from model above all: training would replace it),
    a file, one msx cannot write in, or one whose model card or run config is a file of another kind."""
    from pathlib import Path

    from magsuture.formats.outputs import check_output, check_writable, refuse_inputs

    refuse_inputs(out, inputs, what="folder")
    check_writable(Path(out), "--out", folder=True)
    for name, kind in (("model.yaml", "model"), ("train_config.yaml", "train_config")):
        check_output(Path(out) / name, kind, inputs=[i for i in inputs if i is not None], option="--out")
