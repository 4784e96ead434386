"""Image files: header and EXIF (:mod:`.exif`), decoding and encoding (:mod:`.codecs`), output
format rules (:mod:`.formats`), pixel types and premultiplied alpha (:mod:`.alpha`)."""
