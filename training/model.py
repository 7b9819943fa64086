"""The plantnav scene model: a small fully convolutional network in plain JAX.

The network maps an RGB image (N, 3, H, W) in [0, 1] to an L2-normalised
feature map (N, D, H/4, W/4) and a traversability probability
(N, 1, H/4, W/4). H and W must be multiples of 8 (the context branch runs at
1/8 and is upsampled by 2). The cosine head (class weights) lives outside
the network so that the Rust side can imprint new rows.

Every layer is one an ONNX graph expresses exactly (Conv, Relu, nearest
Resize, Concat, ReduceL2, Max, Div, Sigmoid), so `export.py` reproduces
this forward pass op for op.
"""

import jax
import jax.numpy as jnp

# (name, in, out, kernel, stride, dilation); padding keeps "same" size / stride.
CONVS = [
    ("c1", 3, 16, 3, 2, 1),
    ("c2", 16, 32, 3, 2, 1),
    ("c3", 32, 48, 3, 1, 1),
    ("c4", 48, 64, 3, 2, 1),
    ("c5", 64, 64, 3, 1, 2),
    ("c6", 64, 64, 3, 1, 4),
    ("fuse", 48 + 64, 64, 1, 1, 1),
]
TRAV_HIDDEN = 16
NORM_EPS = 1e-6


def conv_pad(kernel, dilation):
    """Symmetric padding that keeps the size (stride 1) or halves it (stride 2)."""
    return dilation * (kernel - 1) // 2


def init_params(key, dim):
    """He-initialised weights: OIHW kernels and biases, plus the cosine head."""
    layers = CONVS + [("feat", 64, dim, 1, 1, 1), ("trav1", dim, TRAV_HIDDEN, 1, 1, 1), ("trav2", TRAV_HIDDEN, 1, 1, 1, 1)]
    params = {}
    keys = jax.random.split(key, len(layers) + 1)
    for k, (name, cin, cout, ks, _, _) in zip(keys, layers):
        fan_in = cin * ks * ks
        params[name] = {
            "w": jax.random.normal(k, (cout, cin, ks, ks), jnp.float32) * jnp.sqrt(2.0 / fan_in),
            "b": jnp.zeros((cout,), jnp.float32),
        }
    params["head"] = jax.random.normal(keys[-1], (3, dim), jnp.float32)
    return params


def conv(p, x, stride, dilation):
    ks = p["w"].shape[-1]
    pad = conv_pad(ks, dilation)
    y = jax.lax.conv_general_dilated(
        x,
        p["w"],
        window_strides=(stride, stride),
        padding=((pad, pad), (pad, pad)),
        rhs_dilation=(dilation, dilation),
        dimension_numbers=("NCHW", "OIHW", "NCHW"),
    )
    return y + p["b"][None, :, None, None]


def forward(params, rgb):
    """rgb (N, 3, H, W) in [0, 1] -> (features (N, D, H/4, W/4) unit norm, traversability (N, 1, H/4, W/4))."""
    spec = {name: (s, d) for name, _, _, _, s, d in CONVS}
    x = jax.nn.relu(conv(params["c1"], rgb, *spec["c1"]))
    x = jax.nn.relu(conv(params["c2"], x, *spec["c2"]))
    f4 = jax.nn.relu(conv(params["c3"], x, *spec["c3"]))
    x = jax.nn.relu(conv(params["c4"], f4, *spec["c4"]))
    x = jax.nn.relu(conv(params["c5"], x, *spec["c5"]))
    x = jax.nn.relu(conv(params["c6"], x, *spec["c6"]))
    up = jnp.repeat(jnp.repeat(x, 2, axis=2), 2, axis=3)
    x = jax.nn.relu(conv(params["fuse"], jnp.concatenate([f4, up], axis=1), 1, 1))
    raw = conv(params["feat"], x, 1, 1)
    norm = jnp.sqrt(jnp.sum(raw * raw, axis=1, keepdims=True))
    feats = raw / jnp.maximum(norm, NORM_EPS)
    t = jax.nn.relu(conv(params["trav1"], feats, 1, 1))
    trav = jax.nn.sigmoid(conv(params["trav2"], t, 1, 1))
    return feats, trav


def normalised_head(params):
    w = params["head"]
    return w / jnp.maximum(jnp.linalg.norm(w, axis=1, keepdims=True), NORM_EPS)


def count_params(params):
    return sum(int(v.size) for layer in params.values() for v in (layer.values() if isinstance(layer, dict) else [layer]))
