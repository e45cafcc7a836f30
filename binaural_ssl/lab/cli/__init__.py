"""The ``binaural-ssl`` commands of the lab (registered by path in ``binaural_ssl.cli``)."""
