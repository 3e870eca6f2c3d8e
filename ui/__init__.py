"""goatlab's viser browser apps (installed as ``goatlab.ui``); the library never imports them."""
