"""Photos decoded whole, so that a truncated file, one without pixel data or a decompression
bomb is refused where it enters (ingestion, the command line), naming it."""

from __future__ import annotations

import warnings
from pathlib import Path

from PIL import Image, ImageFile, UnidentifiedImageError

from descloc.errors import InputError, MissingInputError

# a photo of more pixels is refused as a decompression bomb (PIL's check, made an error):
# 2.5 times the largest phone sensors' 200 MP
MAX_PHOTO_PIXELS = 500_000_000


def decode_image(path: Path) -> tuple[int, int]:
    """(width, height) of an image decoded whole: a truncated file, one without pixel data,
    an unreadable one or one of more than :data:`MAX_PHOTO_PIXELS` pixels is an InputError
    naming it (PIL's truncated-image tolerance off, its decompression-bomb warning an error)."""
    truncated, limit = ImageFile.LOAD_TRUNCATED_IMAGES, Image.MAX_IMAGE_PIXELS
    ImageFile.LOAD_TRUNCATED_IMAGES, Image.MAX_IMAGE_PIXELS = False, MAX_PHOTO_PIXELS
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", Image.DecompressionBombWarning)
            with Image.open(path) as im:
                im.load()
                w, h = im.size
    except FileNotFoundError:
        raise MissingInputError(f"No image at {path}") from None
    except (Image.DecompressionBombError, Image.DecompressionBombWarning) as e:
        raise InputError(
            f"{path}: not an image that can be read whole ({e}; the limit is "
            f"{MAX_PHOTO_PIXELS} pixels)"
        ) from None
    except (OSError, UnidentifiedImageError, SyntaxError, ValueError) as e:
        raise InputError(f"{path}: not an image that can be read whole ({e})") from None
    finally:
        ImageFile.LOAD_TRUNCATED_IMAGES, Image.MAX_IMAGE_PIXELS = truncated, limit
    return int(w), int(h)
