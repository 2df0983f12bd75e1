"""The T5 prompt-encoder backend, on a tiny random T5 with a tokenizer built offline in the test."""

import numpy as np
import pytest
import torch
from tokenizers import Tokenizer, models, pre_tokenizers
from transformers import PreTrainedTokenizerFast, T5Config, T5EncoderModel

from midas.policy import ActionTokenizer, Policy, PolicyRunner, PromptTokenizer
from midas.policy.collate import collate
from midas.policy.synthetic import SyntheticEpisode, synthetic_sample, tiny_config

torch.set_num_threads(2)


@pytest.fixture(scope="module")
def tiny_t5(tmp_path_factory):
    path = tmp_path_factory.mktemp("tiny_t5")
    words = "put the into and then stop . , a b c d e".split()
    vocab = [("<pad>", 0.0), ("</s>", 0.0), ("<unk>", 0.0)] + [(w, -1.0) for w in words]
    vocab += [(c, -5.0) for c in "abcdefghijklmnopqrstuvwxyz"]
    backend = Tokenizer(models.Unigram(vocab, unk_id=2))
    backend.pre_tokenizer = pre_tokenizers.Metaspace()
    tok = PreTrainedTokenizerFast(tokenizer_object=backend, pad_token="<pad>", eos_token="</s>", unk_token="<unk>")
    tok.save_pretrained(path)
    torch.manual_seed(0)
    T5EncoderModel(
        T5Config(
            vocab_size=len(vocab), d_model=32, d_kv=8, d_ff=64, num_layers=2, num_heads=4, decoder_start_token_id=0
        )
    ).save_pretrained(path)
    return str(path)


@pytest.mark.parametrize("freeze", ("frozen", "last_k"))
def test_t5_backend_trains_and_acts(tiny_t5, freeze):
    cfg = tiny_config(prompt_encoder="t5", lm_name_or_path=tiny_t5, lm_freeze=freeze, lm_train_last_k=1)
    policy = Policy(cfg)
    prompt_tok = PromptTokenizer.from_config(cfg)
    assert prompt_tok.suffix == [prompt_tok.hf.eos_token_id] and prompt_tok.prefix == []
    rng = np.random.default_rng(0)
    batch = collate([synthetic_sample(rng) for _ in range(2)], ActionTokenizer(), prompt_tok)
    policy(batch).loss.backward()
    lm_grads = [p.grad is not None for p in policy.prompt_encoder.lm.parameters()]
    assert any(lm_grads) == (freeze == "last_k") and not all(lm_grads)
    assert policy.prompt_encoder.obj_proj[0].weight.grad is not None  # gradients pass a frozen LM
    ep = SyntheticEpisode(rng)
    runner = PolicyRunner(policy)
    runner.reset(ep.prompt, ep.prompt_assets, ep.meta_info)
    assert runner.act(ep.observation())["pose0_position"].shape == (2,)
