"""`policy.lm_input_grad=false`: the frozen LM runs on detached inputs with autograd off (issue 39's FLOPs the method
does not need). Forward outputs are the method's; only the object tokens' gradient changes, to the residual path."""

from __future__ import annotations

import pytest
import torch

from midas.errors import ConfigError
from midas.policy.prompt_encoder import PromptEncoder
from midas.policy.synthetic import tiny_config

torch.set_num_threads(2)


def _inputs() -> tuple[torch.Tensor, ...]:
    g = torch.Generator().manual_seed(0)
    word_ids = torch.randint(1000, 2000, (2, 7), generator=g)
    obj_tokens = torch.randn(2, 7, 32, generator=g, requires_grad=True)
    is_obj = torch.zeros(2, 7, dtype=torch.bool)
    is_obj[:, 2] = is_obj[:, 4] = True
    valid = torch.ones(2, 7, dtype=torch.bool)
    valid[1, 6] = False
    return word_ids, obj_tokens, is_obj, valid


def _pair() -> tuple[PromptEncoder, PromptEncoder]:
    torch.manual_seed(0)
    on = PromptEncoder(tiny_config()).eval()
    off = PromptEncoder(tiny_config(lm_input_grad=False)).eval()
    off.load_state_dict(on.state_dict())
    return on, off


def test_the_forward_is_the_methods_and_the_object_gradient_takes_only_the_residual_path():
    on, off = _pair()
    word_ids, obj, is_obj, valid = _inputs()
    out_on, out_off = on(word_ids, obj, is_obj, valid), off(word_ids, obj, is_obj, valid)
    torch.testing.assert_close(out_on, out_off)
    weights = torch.randn_like(out_on)
    (grad_on,) = torch.autograd.grad((out_on * weights).sum(), obj)
    (grad_off,) = torch.autograd.grad((out_off * weights).sum(), obj)
    # The residual path alone, by hand: the LM's output held constant.
    objs = on.obj_proj(obj)
    x = torch.where(is_obj.unsqueeze(-1), objs, on.lm.get_input_embeddings()(word_ids))
    h = on.lm(inputs_embeds=x, attention_mask=valid.long()).last_hidden_state.detach()
    by_hand = on.out_proj(h + torch.where(is_obj.unsqueeze(-1), objs, torch.zeros_like(h)))
    (grad_rc,) = torch.autograd.grad((by_hand * weights).sum(), obj)
    torch.testing.assert_close(grad_off, grad_rc)
    assert grad_off.abs().sum() > 0 and not torch.allclose(grad_on, grad_off)  # the LM path carried a gradient


def test_off_records_no_autograd_graph_through_the_lm():
    """No LM node is saved for backward: the FLOPs and the activation memory of its backward are not spent."""
    _, off = _pair()
    word_ids, obj, is_obj, valid = _inputs()
    saved = []
    with torch.autograd.graph.saved_tensors_hooks(lambda t: saved.append(t.numel()) or t, lambda t: t):
        off(word_ids, obj, is_obj, valid)
    on, _ = _pair()
    saved_on = []
    with torch.autograd.graph.saved_tensors_hooks(lambda t: saved_on.append(t.numel()) or t, lambda t: t):
        on(word_ids, obj, is_obj, valid)
    assert sum(saved) * 5 < sum(saved_on)


@pytest.mark.parametrize(
    "overrides",
    [dict(residual_connection=False), dict(lm_freeze="trainable"), dict(lm_freeze="last_k")],
)
def test_off_is_refused_where_it_would_starve_the_object_tokens_or_save_nothing(overrides):
    with pytest.raises(ConfigError, match="policy.lm_input_grad=false needs"):
        tiny_config(lm_input_grad=False, **overrides)


def test_train_speed_sets_a_policy_switch_yaml_typed_and_refuses_a_bare_word(capsys):
    """`benchmarks/train_speed.py --policy lm_input_grad=false` is how the switch's A/B is timed (docs/training.md)."""
    from benchmarks.train_speed import parser

    args = parser().parse_args(["--policy", "lm_input_grad=false", "--policy", "match_weight=0.1"])
    assert args.policy_set == [("lm_input_grad", False), ("match_weight", 0.1)]
    with pytest.raises(SystemExit):
        parser().parse_args(["--policy", "lm_input_grad"])
    assert "expected KEY=VALUE" in capsys.readouterr().err
