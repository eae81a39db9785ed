"""The study: workflows (:mod:`.workflow`), executing one run into the store (:mod:`.execute`),
the dask sweep (:mod:`.sweep`) and batch clusters (:mod:`.clusters`)."""
