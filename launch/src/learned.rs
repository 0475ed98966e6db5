//! The learned (D3Former) registration path, stage by stage (the model engineer fills this in).
