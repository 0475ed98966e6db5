//! Tensor messages over iceoryx2 shared memory (the pipeline engineer fills this in).
