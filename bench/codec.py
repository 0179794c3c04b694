"""Codec cost: Steady's codec (msgpack + its own validation) against msgspec, per message, in µs.

Messages: a 64-transition Pendulum batch (observation 3, action 1), a 64-transition HalfCheetah
batch (observation 26, action 6, PyBullet's spaces) and the PolicyWeights of a [400, 300] gSDE SAC
actor for HalfCheetah (latent 26->400->300, mu 300->6, log_std [300, 6]; 537 KB).

For each message and each codec, encode and decode are timed with ``timeit`` (best of ``--repeat``
runs of ``--number`` calls, µs per call):

- ``steady``: ``steady_shared.protocol.codec.encode`` / ``decode(..., expect=cls)``, everything the protocol
  checks included (ids, ranges, dtypes, shapes, finiteness, batch consistency).
- ``msgspec``: the same wire map declared as ``msgspec.Struct`` types (tag ``"type"``, forbid unknown
  fields, ranges as ``Meta`` constraints) decoded with ``msgspec.msgpack.Decoder``, plus the checks
  msgspec cannot express (dtype string, data length against shape, finiteness of array data, equal
  batch sizes) and the ``np.frombuffer`` views, so both sides end with the same validated numpy data.
  Encode builds the Structs from the message and packs them with ``msgspec.msgpack.Encoder`` after
  the same array checks. ``same wire`` says whether its bytes equal the steady codec's (msgspec
  writes the tag first, so the map order differs).

msgspec is optional (``.venv/bin/pip install msgspec==0.22.0``); without it only ``steady`` is timed.

    .venv/bin/python bench/codec.py
    .venv/bin/python bench/codec.py --smoke   # 20 calls x 2 runs: SMOKE figures
"""

import argparse
import functools
import json
import math
import timeit
from collections.abc import Callable
from typing import Annotated, Any

import _smoke as smoke
import numpy as np
from steady_shared.protocol.codec import decode, encode
from steady_shared.protocol.messages import Message, PolicyWeights, TransitionBatch

try:
    import msgspec
except ImportError:  # the comparison is optional
    msgspec = None  # type: ignore[assignment]


def batch(n: int, obs_dim: int, act_dim: int) -> TransitionBatch:
    rng = np.random.default_rng(0)
    return TransitionBatch(
        run_id="bench",
        actor_id="actor-0",
        seq=12345,
        policy_version=17,
        observations=rng.standard_normal((n, obs_dim)).astype(np.float32),
        actions=rng.uniform(-1, 1, (n, act_dim)).astype(np.float32),
        rewards=rng.standard_normal(n).astype(np.float32),
        next_observations=rng.standard_normal((n, obs_dim)).astype(np.float32),
        terminated=np.zeros(n, bool),
        truncated=np.arange(n) == n - 1,
    )


def weights(obs_dim: int = 26, act_dim: int = 6, arch: tuple[int, ...] = (400, 300)) -> PolicyWeights:
    rng = np.random.default_rng(1)
    arrays: dict[str, np.ndarray] = {}
    last = obs_dim
    for i, width in enumerate(arch):
        arrays[f"latent.{i}.weight"] = rng.standard_normal((width, last)).astype(np.float32)
        arrays[f"latent.{i}.bias"] = rng.standard_normal(width).astype(np.float32)
        last = width
    arrays["mu.weight"] = rng.standard_normal((act_dim, last)).astype(np.float32)
    arrays["mu.bias"] = rng.standard_normal(act_dim).astype(np.float32)
    arrays["log_std"] = np.full((last, act_dim), -2.0, np.float32)
    config: dict[str, Any] = {
        "distribution": "sde_latent",
        "net_arch": list(arch),
        "activation": "relu",
        "log_std_init": -2.0,
        "full_std": True,
        "use_expln": False,
        "clip_mean": 2.0,
    }
    return PolicyWeights(
        run_id="bench", version=42, num_timesteps=10_000, n_updates=9_000, arrays=arrays, config=config
    )


# -- the same protocol in msgspec ------------------------------------------------------------------

if msgspec is not None:
    Meta = msgspec.Meta
    Id = Annotated[str, Meta(pattern=r"^[A-Za-z0-9_.-]{1,64}$")]
    Count = Annotated[int, Meta(ge=0, le=2**63 - 1)]
    Version = Annotated[int, Meta(ge=-1, le=2**63 - 1)]
    Dim = Annotated[int, Meta(ge=0, le=2**31 - 1)]
    Name = Annotated[str, Meta(min_length=1, max_length=256)]

    class Array(msgspec.Struct, forbid_unknown_fields=True):
        dtype: str
        shape: Annotated[list[Dim], Meta(max_length=32)]
        data: bytes

    class Batch(msgspec.Struct, tag_field="type", tag="transition_batch", forbid_unknown_fields=True):
        v: Annotated[int, Meta(ge=2, le=3)]
        run_id: Id
        actor_id: Id
        seq: Count
        policy_version: Version
        observations: Array
        actions: Array
        rewards: Array
        next_observations: Array
        terminated: Array
        truncated: Array

    Scalar = str | int | float | bool | list[int]

    class Weights(msgspec.Struct, tag_field="type", tag="policy_weights", forbid_unknown_fields=True):
        v: Annotated[int, Meta(ge=2, le=3)]
        run_id: Id
        version: Count
        num_timesteps: Count
        n_updates: Count
        arrays: Annotated[dict[Name, Array], Meta(min_length=1, max_length=4096)]
        config: Annotated[dict[Name, Scalar], Meta(max_length=4096)]


def msgspec_codec() -> tuple[Callable[[Any], bytes], Callable[[bytes], Any]]:
    """Return (encode, decode) for TransitionBatch and PolicyWeights declared as msgspec Structs."""
    decoder = msgspec.msgpack.Decoder(Batch | Weights)
    encoder = msgspec.msgpack.Encoder()
    np_dtypes = {"<f4": np.dtype("<f4"), "|b1": np.dtype("|b1")}

    def view(a: Any, dtype: str, finite: bool, ndim: int | None = None) -> np.ndarray:
        if a.dtype != dtype:
            raise ValueError("dtype")
        if ndim is not None and len(a.shape) != ndim:
            raise ValueError("ndim")
        if math.prod(max(d, 1) for d in a.shape) > 2**31 - 1:
            raise ValueError("elements")
        t = np_dtypes[dtype]
        if len(a.data) != math.prod(a.shape) * t.itemsize:
            raise ValueError("length")
        out = np.frombuffer(a.data, dtype=t).reshape(a.shape)
        if finite and not math.isfinite(np.vdot(out, out)) and not np.isfinite(out).all():
            raise ValueError("non-finite")
        if dtype == "|b1" and a.data.translate(None, b"\x00\x01"):
            raise ValueError("bool bytes")
        return out

    def wire_array(x: np.ndarray, dtype: str, finite: bool) -> Any:
        if x.dtype.str != dtype:
            raise ValueError("dtype")
        if finite and not math.isfinite(np.vdot(x, x)) and not np.isfinite(x).all():
            raise ValueError("non-finite")
        return Array(dtype=dtype, shape=list(x.shape), data=x.tobytes())

    def dec(data: bytes) -> Any:
        msg = decoder.decode(data)
        if isinstance(msg, Batch):
            arrays = {
                "observations": view(msg.observations, "<f4", True),
                "actions": view(msg.actions, "<f4", True),
                "rewards": view(msg.rewards, "<f4", True, 1),
                "next_observations": view(msg.next_observations, "<f4", True),
                "terminated": view(msg.terminated, "|b1", False, 1),
                "truncated": view(msg.truncated, "|b1", False, 1),
            }
            n = arrays["observations"].shape[0]
            if n < 1 or any(a.shape[0] != n for a in arrays.values()):
                raise ValueError("batch sizes")
            return TransitionBatch(
                run_id=msg.run_id,
                actor_id=msg.actor_id,
                seq=msg.seq,
                policy_version=msg.policy_version,
                **arrays,
            )
        return PolicyWeights(
            run_id=msg.run_id,
            version=msg.version,
            num_timesteps=msg.num_timesteps,
            n_updates=msg.n_updates,
            arrays={k: view(a, "<f4", True) for k, a in msg.arrays.items()},
            config=msg.config,
        )

    def enc(msg: Any) -> bytes:
        if isinstance(msg, TransitionBatch):
            f4 = {
                k: wire_array(getattr(msg, k), "<f4", True)
                for k in ("observations", "actions", "rewards", "next_observations")
            }
            b1 = {k: wire_array(getattr(msg, k), "|b1", False) for k in ("terminated", "truncated")}
            return encoder.encode(
                Batch(
                    v=2,
                    run_id=msg.run_id,
                    actor_id=msg.actor_id,
                    seq=msg.seq,
                    policy_version=msg.policy_version,
                    **f4,
                    **b1,
                )
            )
        return encoder.encode(
            Weights(
                v=2,
                run_id=msg.run_id,
                version=msg.version,
                num_timesteps=msg.num_timesteps,
                n_updates=msg.n_updates,
                arrays={k: wire_array(a, "<f4", True) for k, a in msg.arrays.items()},
                config=msg.config,
            )
        )

    return enc, dec


F4_FIELDS = ("observations", "actions", "rewards", "next_observations")


def best_us(fn: Callable[[], Any], number: int, repeat: int) -> float:
    return min(timeit.repeat(fn, number=number, repeat=repeat)) / number * 1e6


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--number", type=int, default=2000, help="calls per timing run (weights: /50)")
    parser.add_argument("--repeat", type=int, default=7, help="timing runs; the best one counts")
    parser.add_argument("--json", help="also write the figures to this file")
    smoke.add_flag(parser)
    args = parser.parse_args(argv)
    if args.smoke:
        smoke.banner("codec")
        args.number, args.repeat = 50, 2

    cases: dict[str, Message] = {
        "pendulum batch (64 x obs 3, act 1)": batch(64, 3, 1),
        "halfcheetah batch (64 x obs 26, act 6)": batch(64, 26, 6),
        "weights [400, 300] (halfcheetah gSDE)": weights(),
    }
    other = msgspec_codec() if msgspec is not None else None
    rows: list[dict[str, Any]] = []
    for label, msg in cases.items():
        number = max(1, args.number // 50) if isinstance(msg, PolicyWeights) else args.number
        data = encode(msg)
        cls = type(msg)
        row: dict[str, Any] = {"message": label, "bytes": len(data)}
        row["steady_encode_us"] = best_us(functools.partial(encode, msg), number, args.repeat)
        row["steady_decode_us"] = best_us(functools.partial(decode, data, expect=cls), number, args.repeat)
        if other is not None:
            enc, dec = other
            assert dec(data) == msg, "the msgspec decoder must read the steady wire"
            row["msgspec_same_wire"] = enc(msg) == data
            row["msgspec_encode_us"] = best_us(functools.partial(enc, msg), number, args.repeat)
            row["msgspec_decode_us"] = best_us(functools.partial(dec, data), number, args.repeat)
        rows.append(row)

    print(
        f"{'message':40} {'bytes':>8} {'encode steady':>14} {'msgspec':>8} {'ratio':>6} "
        f"{'decode steady':>14} {'msgspec':>8} {'ratio':>6}  same wire"
    )
    for row in rows:
        line = f"{row['message']:40} {row['bytes']:>8,}"
        for op in ("encode", "decode"):
            ours = row[f"steady_{op}_us"]
            line += f" {ours:>11.1f} µs"
            if (theirs := row.get(f"msgspec_{op}_us")) is not None:
                line += f" {theirs:>5.1f} µs {ours / theirs:>5.2f}x"
        if "msgspec_same_wire" in row:
            line += f"  {row['msgspec_same_wire']}"
        print(line)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)
    if args.smoke:
        smoke.figures("codec", {row["message"]: row for row in rows})


if __name__ == "__main__":
    main()
