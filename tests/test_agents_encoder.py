"""The encoders (cnaplib.agents.encoder): the convolutional encoder of image-like observations."""

import pytest
import torch

from cnaplib.agents import make_agent


def test_conv_encoder_reads_images_and_their_flat_copies():
    agent = make_agent("xlvin-r", 3 * 8 * 8, 8, seed=0, encoder_shape=(3, 8, 8))
    images = torch.rand(5, 3, 8, 8)
    dist, value = agent.policy_and_value(images)
    assert dist.logits.shape == (5, 8) and value.shape == (5,)
    torch.testing.assert_close(agent.encoder(images), agent.encoder(images.flatten(1)))  # replay negatives are flat
    # Translation equivariance of the convolutions: shifting the picture shifts the feature maps.
    conv = agent.encoder.net[:4]
    shifted = torch.roll(images, 1, dims=-1)
    inner = (slice(None), slice(None), slice(None), slice(3, 6))  # columns whose view meets neither edge nor the wrap
    torch.testing.assert_close(conv(shifted)[inner], torch.roll(conv(images), 1, dims=-1)[inner])
    agent.auxiliary_loss(images, dist.sample(), images).backward()  # TransE through the conv encoder
    assert agent.encoder.net[0].weight.grad.abs().sum() > 0
    with pytest.raises(ValueError, match="encoder_shape"):
        make_agent("ppo", 100, 8, encoder_shape=(3, 8, 8))
