"""Reading and writing what the bench produces: tlog, DataFlash, benchtool CSV, sidecars, export."""
