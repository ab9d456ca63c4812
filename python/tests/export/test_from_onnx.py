"""attt2m.export.from_onnx: the exported graphs give back the PyTorch models they came from."""
import json

import pytest
import torch

from attt2m.training.checkpoint import load_gpt, load_vq
from attt2m.export.from_onnx import gpt_from_graphs, rebuild, vq_from_graph
from attt2m.export.random_init import write_random_checkpoints


def test_graphs_give_back_every_weight(exported, tmp_path):
    gen = json.loads((exported.out / "manifest.json").read_text())["generator"]
    gpt0, _ = load_gpt(exported.gpt)
    torch.manual_seed(123)                                  # the rebuild must not depend on the RNG
    gpt = gpt_from_graphs(exported.out, gen)
    sd0, sd = gpt0.state_dict(), gpt.state_dict()
    assert sd0.keys() == sd.keys() and all(torch.equal(sd0[k], sd[k]) for k in sd0)
    vq0, _ = load_vq(exported.vq)
    vq, _ = vq_from_graph(exported.out, exported.vq)
    sd0, sd = vq0.state_dict(), vq.state_dict()
    assert all(torch.equal(sd0[k], sd[k]) for k in sd0)
    r = rebuild(exported.out, exported.vq, tmp_path)        # + the export's parity check
    assert r["parity_max_abs"]["logits"] <= 1e-4
    gpt2, meta = load_gpt(tmp_path / "gpt")
    assert meta["vq"] and load_vq(meta["vq"])[0].cfg == vq0.cfg
    assert all(torch.equal(gpt2.state_dict()[k], v) for k, v in gpt0.state_dict().items())


def test_an_encoder_with_other_codes_is_refused(exported, tmp_path):
    other, _ = write_random_checkpoints(tmp_path, "tiny", seed=1, max_codes=20)
    with pytest.raises(ValueError, match="codebook is not the one"):
        vq_from_graph(exported.out, other)


def test_decoder_only_checkpoints_generate_as_the_model_and_are_not_trained_on(exported, tmp_path):
    """--decoder-only: an encoder run with another codebook (a rerun on another CPU) still gives
    checkpoints that pass the parity check; training refuses the VQ one where its encoder is used."""
    from types import SimpleNamespace

    from attt2m.models.config import preset
    from attt2m.training.cli import make_trainer
    from attt2m.export.from_onnx import main

    ck = torch.load(exported.vq / "ckpt.pt", weights_only=False)     # the same run, drifted elsewhere
    ck["model"] = {k: v + 0.5 if k == "quantizer.codebook" or k.startswith("encoder.") else v for k, v in ck["model"].items()}
    other = tmp_path / "other"
    other.mkdir()
    torch.save(ck, other / "ckpt.pt")
    out = tmp_path / "rebuilt"
    assert main(["--models", str(exported.out), "--encoder", str(other), "--out", str(out)]) == 2
    r = rebuild(exported.out, other, out, decoder_only=True)
    assert r["parity_max_abs"]["features"] <= 1e-4
    vq0, vq = load_vq(exported.vq)[0].state_dict(), load_vq(out / "vq")
    assert vq[1]["decoder_only"] and all(torch.equal(vq0[k], v) for k, v in vq[0].state_dict().items()
                                         if k.startswith(("decoder.", "quantizer.codebook")))
    gpt_cfg = preset("gpt", "tiny")
    args = SimpleNamespace(data=str(tmp_path), vq=str(out / "vq"), init=None, device="cpu", out=str(tmp_path / "g"))
    with pytest.raises(ValueError, match="decoder-only checkpoint"):
        make_trainer("gpt", gpt_cfg, args)


def test_a_caption_reading_decoder_comes_back_with_its_config(tmp_path):
    """The encoder run may have the codes-only config (the shipped recipe's runs/repro/vq): the
    rebuilt VQ takes FiLM's size from the graph and holds every weight of the exported one."""
    from attt2m.export.run import export

    vq_run, gpt_run = write_random_checkpoints(tmp_path / "runs", "tiny", seed=0, max_codes=20, decoder_text_dim=384)
    export(vq_run, gpt_run, tmp_path / "models", min_codes=2)
    ck = torch.load(vq_run / "ckpt.pt", weights_only=False)
    ck["config"]["model"]["decoder_text_dim"] = 0                 # as a codes-only run of the same encoder
    ck["model"] = {k: v for k, v in ck["model"].items() if not k.startswith("decoder.film.")}
    (tmp_path / "enc").mkdir()
    torch.save(ck, tmp_path / "enc" / "ckpt.pt")
    vq, meta = vq_from_graph(tmp_path / "models", tmp_path / "enc")
    assert vq.reads_sentence and meta["config"]["model"]["decoder_text_dim"] == 384
    ref = load_vq(vq_run)[0].state_dict()
    assert ref.keys() == vq.state_dict().keys()
    assert all(torch.equal(ref[k], v) for k, v in vq.state_dict().items())


def test_graphs_with_other_nodes_between_the_weights_rebuild(exported, tmp_path):
    """Another torch's exporter writes other (weightless) nodes between the weights: the weights are
    matched in graph order by input slot and shape, not by node index."""
    import shutil

    import onnx
    from onnx import helper

    gen = json.loads((exported.out / "manifest.json").read_text())["generator"]
    shutil.copytree(exported.out, tmp_path / "m")
    for name in ("word_kv", "generator_step"):
        path = tmp_path / "m" / f"{name}.onnx"
        g = onnx.load(str(path))
        extra = [helper.make_node("Constant", [], [f"unused_{k}"], value=helper.make_tensor(f"c{k}", onnx.TensorProto.FLOAT, [1], [0.0]))
                 for k in range(3)]
        nodes = list(g.graph.node)
        del g.graph.node[:]
        g.graph.node.extend(extra[:2] + nodes[:1] + extra[2:] + nodes[1:])
        onnx.save(g, str(path))
    gpt0 = gpt_from_graphs(exported.out, gen)
    gpt = gpt_from_graphs(tmp_path / "m", gen)
    assert all(torch.equal(gpt0.state_dict()[k], v) for k, v in gpt.state_dict().items())
