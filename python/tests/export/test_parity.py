"""Python onnxruntime vs PyTorch on random-init tiny checkpoints: step logits / KV cache /
cross-attention within 1e-4, identical seeded token sequences, decoded joints within 1e-4."""
import numpy as np
import pytest
import torch

from attt2m.motion.features import recover_joints
from attt2m.models.gla import TorchStepper
from attt2m.models.sample import sample_tokens
from attt2m.motion.skeleton import T2M

ATOL = 1e-4
PROMPTS20 = [
    ("a person walks forward", 0), ("a person walks forward", 1), ("a person runs in a circle", 2),
    ("someone jumps", 3), ("a man waves with his left hand", 4), ("a man waves with his right hand", 4),
    ("the person sits down", 5), ("a woman kicks high with the right leg", 6), ("dance!", 7),
    ("a person crawls on the floor, then stands up.", 8), ("the figure bows", 9), ("turn left", 10),
    ("someone throws a ball overhand with the left arm", 11), ("a person squats twice", 12),
    ("walking backwards slowly", 13), ("a person does jumping jacks", 2 ** 32 - 1), ("🙂", 14),
    ("the man stumbles and catches his balance", 15), ("a person climbs stairs", 123456789),
    ("with both arms outstretched at the side, bent at the elbow, the person raises arms straight overhead", 16),
]


def torch_codes(gpt, text, seed, **s):
    step = TorchStepper(gpt, text.words, text.sentence, guided=s.get("guidance", 1.0) != 1)
    return sample_tokens(step, seed=seed, end_id=gpt.cfg.end_id, max_codes=gpt.cfg.max_codes, **s), step


def test_step_outputs_match_torch(backend, torch_models):
    gpt = torch_models[0]
    sess = backend.sessions["generator_step"]
    g = torch.Generator().manual_seed(0)
    for prompt in ("a person walks forward", "jump", PROMPTS20[-1][0]):
        text = backend.text(prompt)
        sentence = torch.from_numpy(text.sentence)[None]
        words = torch.from_numpy(text.words)[None]
        mask = torch.ones(1, words.shape[1])
        word_key, word_value = backend.sessions["word_kv"].run(None, {"words": words.numpy()})
        past = gpt.empty_cache(1)
        code = 0
        for p in range(gpt.cfg.max_codes):
            with torch.no_grad():
                ref = gpt.step(torch.tensor([[code]]), torch.tensor([p]), sentence, words, mask, *past)
            got = sess.run(None, {"code": np.array([[code]]), "position": np.array([p]),
                                  "sentence": sentence.numpy(), "word_key": word_key, "word_value": word_value, "word_mask": mask.numpy(),
                                  "past_key": past[0].numpy(), "past_value": past[1].numpy()})
            for name, a, b in zip(("logits", "present_key", "present_value", "cross_attention"), got, ref):
                assert a.shape == tuple(b.shape), name
                np.testing.assert_allclose(a, b.numpy(), atol=ATOL, rtol=0, err_msg=f"{name} at position {p}")
            past = ref[1], ref[2]
            code = int(torch.randint(0, gpt.cfg.codebook_size, (1,), generator=g))


def test_step_batch_with_padded_words(backend, torch_models):
    """B = 2, different word counts (padding masked): still the torch step."""
    gpt = torch_models[0]
    a, b = backend.text("a person walks forward and turns"), backend.text("jump")
    N = len(a.words)
    words = np.zeros((2, N, 384), np.float32)
    words[0], words[1, :len(b.words)] = a.words, b.words
    mask = np.zeros((2, N), np.float32)
    mask[0], mask[1, :len(b.words)] = 1, 1
    sentence = np.stack([a.sentence, b.sentence])
    word_key, word_value = backend.sessions["word_kv"].run(None, {"words": words})  # padded rows too
    past = gpt.empty_cache(2)
    for p, codes in enumerate(([0, 0], [3, 7], [5, 1])):
        code = np.array(codes, np.int64)[:, None]
        with torch.no_grad():
            ref = gpt.step(torch.from_numpy(code), torch.tensor([p]), torch.from_numpy(sentence),
                           torch.from_numpy(words), torch.from_numpy(mask), *past)
        got = backend.sessions["generator_step"].run(None, {
            "code": code, "position": np.array([p]), "sentence": sentence, "word_key": word_key,
            "word_value": word_value, "word_mask": mask,
            "past_key": past[0].numpy(), "past_value": past[1].numpy()})
        for x, y in zip(got, ref):
            np.testing.assert_allclose(x, y.numpy(), atol=ATOL, rtol=0)
        assert np.all(got[3][:, 1, :, len(b.words):] < 1e-6)  # no attention on padding
        past = ref[1], ref[2]


@pytest.mark.parametrize("sampling", [{}, {"temperature": 0.7, "top_k": 5, "min_codes": 4}, {"guidance": 2.5}])
def test_identical_tokens_for_20_seeded_prompts(backend, torch_models, sampling):
    """also with classifier-free guidance: both backends step the caption and the empty caption as
    one batch of two rows"""
    gpt = torch_models[0]
    s = {"temperature": 1.0, "top_k": 0, "min_codes": backend.sampling["min_codes"], "guidance": 1.0, **sampling}
    all_codes = []
    def onnx_sample(text, seed, **s):      # the stepper itself: this random model has no cond_drop,
        step = backend.stepper(text, guided=s["guidance"] != 1)            # so sample() refuses guidance
        codes = sample_tokens(step, seed=seed, end_id=backend.gen["end_id"], max_codes=backend.gen["max_codes"], **s)
        return codes, np.stack(step.attention)

    for prompt, seed in PROMPTS20:
        text = backend.text(prompt)
        onnx_codes, attention = onnx_sample(text, seed, **s)
        ref, step = torch_codes(gpt, text, seed, **s)
        assert onnx_codes == ref, (prompt, seed)
        np.testing.assert_allclose(attention, np.stack(step.attention), atol=ATOL, rtol=0)
        assert len(onnx_codes) >= s["min_codes"]
        all_codes.append(tuple(onnx_codes))
    assert all_codes[0] != all_codes[1]  # same prompt, other seed
    assert len(set(all_codes)) > len(all_codes) // 2
    if s["guidance"] != 1:                # guidance changes what is sampled
        plain = [tuple(onnx_sample(backend.text(p), seed, **{**s, "guidance": 1.0})[0]) for p, seed in PROMPTS20]
        assert plain != all_codes
        with pytest.raises(ValueError, match="without cond_drop"):
            backend.sample(backend.text("a person walks"), 0, guidance=s["guidance"])


def test_decoded_joints_match_torch(backend, torch_models):
    _, vq, mean, std = torch_models
    for prompt, seed in PROMPTS20[:6]:
        codes = backend.generate(prompt, seed).codes
        feats = backend.decode(codes)
        with torch.no_grad():
            ref = vq.decode(torch.tensor([codes]))[0].numpy() * std + mean
        assert feats.shape == (4 * len(codes), T2M.feature_dim)
        np.testing.assert_allclose(feats, ref, atol=ATOL, rtol=0)
        np.testing.assert_allclose(recover_joints(feats, T2M), recover_joints(ref, T2M), atol=ATOL, rtol=0)


def test_attention_rows(backend):
    g = backend.generate("a person waves with the left hand", 3)
    L, H = backend.gen["n_layer_local"], backend.gen["n_head"]
    assert g.attention.shape[1:] == (L, H, len(g.pieces))
    assert g.attention.shape[0] in (len(g.codes), len(g.codes) + 1)  # + the step that chose end
    assert np.all(g.attention[0] == 0)                                # position 0: the sentence token
    np.testing.assert_allclose(g.attention[1:].sum(-1), 1, atol=1e-5)
    assert g.pieces == ["a", "person", "waves", "with", "the", "left", "hand"]


@pytest.fixture(scope="module")
def exported_fp16(exported, tmp_path_factory):
    from attt2m.export.run import export

    out = tmp_path_factory.mktemp("fp16") / "models"
    report = export(exported.vq, exported.gpt, out, graph_weights="fp16", min_codes=2)
    return out, report


def test_fp16_graph_weights(exported, exported_fp16, torch_models):
    """--graph-weights fp16: about half the bytes; token-exact with the torch model whose weights are
    rounded to fp16 the same way; the measured distance to the fp32 weights is reported."""
    import copy
    import json

    from attt2m.runtime.onnx_backend import OnnxBackend
    from attt2m.export.quantize import round_weights_fp16

    out, report = exported_fp16
    m16 = json.loads((out / "manifest.json").read_text())
    m32 = json.loads((exported.out / "manifest.json").read_text())
    for key in ("generator_step", "vq_decoder"):
        assert m16["files"][key]["bytes"] < 0.6 * m32["files"][key]["bytes"], key
        assert m16["precision"][key] == "fp16 weights, fp32 compute"
    assert m32["precision"]["generator_step"] == "fp32 weights, fp32 compute"
    assert report["max_abs_vs_fp32_torch"]["logits"] > 0  # not the fp32 graph
    gpt = copy.deepcopy(torch_models[0])
    round_weights_fp16(gpt)
    b = OnnxBackend(out)
    for prompt, seed in PROMPTS20:
        text = b.text(prompt)
        codes, _ = b.sample(text, seed)
        ref, _ = torch_codes(gpt, text, seed, min_codes=2, temperature=b.sampling["temperature"])  # the manifest's defaults
        assert codes == ref, (prompt, seed)


def test_generator_without_word_attention_is_refused(tmp_path):
    """A w/o-LA ablation never reads the words (word_key/value, word_mask); the web's
    feeds would not fit the graph: refused with the reason."""
    from attt2m.models.config import preset
    from attt2m.models.gla import GLATransformer
    from attt2m.export.generator_step import export_generator_step

    cfg = preset("gpt", "tiny").model
    cfg.local_attention = False
    with pytest.raises(ValueError, match=r"local_attention=False.*does not read \['word_key', 'word_mask', 'word_value'\]"):
        export_generator_step(GLATransformer(cfg), tmp_path / "g.onnx")


def test_caption_reading_decoder_exports_with_its_sentence_input(tmp_path):
    """A VQ decoder with FiLM (VQConfig.decoder_text_dim): vq_decoder.onnx takes the prompt's
    sentence feature, the manifest says so, and the backend's decoded joints match torch for it."""
    from attt2m.runtime.onnx_backend import OnnxBackend
    from attt2m.training.checkpoint import load_vq
    from attt2m.export.run import export
    from attt2m.export.random_init import write_random_checkpoints

    vq_run, gpt_run = write_random_checkpoints(tmp_path / "runs", "tiny", seed=0, max_codes=20, decoder_text_dim=384)
    out = tmp_path / "models"
    export(vq_run, gpt_run, out, min_codes=2)
    b = OnnxBackend(out)
    assert b.manifest["decoder"] == {"inputs": ["codes", "sentence"], "reads_sentence": True, "code_layers": 1}
    assert [i.name for i in b.sessions["vq_decoder"].get_inputs()] == ["codes", "sentence"]
    vq, meta = load_vq(vq_run)
    codes = [3, 1, 4, 1, 5]
    feats = {}
    for prompt in ("a person waves with the left hand", "a person quickly runs forward"):
        s = b.text(prompt).sentence
        feats[prompt] = b.decode(codes, s)
        with torch.no_grad():
            ref = vq.decode(torch.tensor([codes]), torch.from_numpy(s)[None])[0].numpy() * meta["std"] + meta["mean"]
        np.testing.assert_allclose(feats[prompt], ref, atol=ATOL, rtol=0)
    a, c = feats.values()
    assert np.abs(a - c).max() > 1e-3                       # the caption changes the motion
    with pytest.raises(ValueError, match="sentence feature"):
        b.decode(codes)
    g = b.generate("a person waves with the left hand", 1)  # generate() hands the prompt's sentence on
    np.testing.assert_allclose(g.features, b.decode(g.codes, g.text.sentence), atol=0, rtol=0)
