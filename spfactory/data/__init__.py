"""Read spfactory shards in your own training code.

    from spfactory.data import SPDataset, collate
    dataset = SPDataset("out/sim-demo", split="train", shuffle=True, seed=0, as_tensors=True)
    loader = torch.utils.data.DataLoader(dataset, batch_size=8, num_workers=2, collate_fn=collate)

Each sample is a dict: `image` (the scene without the object), `image_with_object`, `target`
(the SP mask: union of the objects' masks), `category`, `objects` (with decoded masks),
`receptacles`, `receptacle_ids`, `surface`, `depth` (metres), `camera`, `key`, `meta`, and the
render-sim placement labels `placement`, `geometry`, `reachable` (None where a sample has none;
an output of `download` or `load` alone has `image_with_object` only: `image` and `target` are None).
A sample of a newer format version (`schema_version`) raises `SampleFormatError`.
Shards are split explicitly: first across ranks (distributed training), then across DataLoader
workers, after a seeded shuffle of the shard list that changes with `set_epoch`."""

from spfactory.core.lazy import lazy_attributes
from spfactory.core.sample import SampleFormatError

_HOMES = {"SPDataset": "dataset", "collate": "dataset", "decode_sample": "decode", "shard_paths": "dataset"}
__all__ = ["SampleFormatError", *_HOMES]
__getattr__ = lazy_attributes(__name__, _HOMES)
