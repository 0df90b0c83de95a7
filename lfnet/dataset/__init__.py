"""The light-field data-set format: manifest and shard checks (:mod:`.manifest`) and the reader (:mod:`.reader`);
summaries and previews of a data set on disk (:mod:`.info`). ``data_gen`` writes it; training and evaluation read it."""

from lfnet.dataset.reader import *  # noqa: F403  (the format's names, as before the package split)
from lfnet.dataset.reader import __all__  # noqa: F401
