"""VLM box baselines: the appendix's LLaVA and GPT-4V prompts, verbatim, through any
OpenAI-compatible chat-completions API; the answer's boxes become the SP mask.

Answers are parsed leniently, line by line: a box is four numbers separated by commas,
semicolons or spaces, in brackets or parentheses (or bare, when a line has no bracketed box);
`NONE` means no place. Coordinates are fractions
of the image in [0, 1] (a little outside, up to 0.05, is clipped); a box with numbers further
out of range, zero area, or a line with no box is dropped and recorded as a problem."""

from __future__ import annotations

import base64
import re
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from spfactory.core.errors import UserError

if TYPE_CHECKING:
    import requests

# Appendix C, "LLaVA", verbatim; <object_category> is replaced by the category.
LLAVA_PROMPT = (
    "You are a smart assistive robot tasked with cleaning this house. Localize the area in image as a "
    "bounding box in normalized coordinates to place the <object_category>"
)

# Appendix C, "GPT4V", verbatim (paragraphs as in the paper); <object_type> is replaced by the category.
GPT4V_PROMPT = (
    "Here is an image of an indoor living environment. We would like to determine all places in the image "
    "where one could potentially place an object of type <object_type> so that environment remains tidy. "
    "For example, you should not place a blender on the floor as blenders are not typically found on the floor.\n"
    "\n"
    "Please respond, in text, with a list of bounding box coordinates of potential locations. These bounding "
    "box coordinates should be of the form\n"
    "\n"
    "[min x, min y, max x, max y]\n"
    "\n"
    "where x and y are 0-1 valued and correspond to the fraction of the image along the width and height of "
    "the image with the top left of the image as the origin. Each set of coordinates should be on a new line. "
    "If there are no locations in the image where a <object_type> could be placed, respond only with \u2018NONE\u2019. "
    "Respond ONLY with these coordinates or NONE, do not include any other text in your response."
)

PROMPTS = {"llava": (LLAVA_PROMPT, "<object_category>"), "gpt4v": (GPT4V_PROMPT, "<object_type>")}

OUT_OF_RANGE_TOLERANCE = 0.05
_NUMBER = r"[-+]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][-+]?\d+)?"
_SEP = r"\s*[,;\s]\s*"
_FOUR = rf"({_NUMBER}){_SEP}({_NUMBER}){_SEP}({_NUMBER}){_SEP}({_NUMBER})"
_BRACKETED = re.compile(rf"[\[(]\s*{_FOUR}\s*[\])]")
_BARE = re.compile(_FOUR)
_NONE = re.compile(r"^\W*none\W*$", re.IGNORECASE)


def prompt_for(kind: str, category: str) -> str:
    text, placeholder = PROMPTS[kind]
    return text.replace(placeholder, category)


@dataclass
class Parsed:
    boxes: list[tuple[float, float, float, float]] = field(default_factory=list)  # normalised xyxy
    problems: list[str] = field(default_factory=list)
    none: bool = False  # the model said NONE


def parse_boxes(answer: str) -> Parsed:
    """Boxes (normalised xyxy, clipped to [0, 1]) from a VLM's answer, and what could not be read."""
    parsed = Parsed()
    for line in answer.splitlines():
        if not line.strip():
            continue
        if _NONE.match(line):
            parsed.none = True
            continue
        # bracketed boxes first: in "1. [0.1, 0.2, 0.3, 0.4]" the list number is not a coordinate
        matches = _BRACKETED.findall(line) or _BARE.findall(line)
        if not matches:
            parsed.problems.append(f"no box in {line.strip()[:80]!r}")
        for numbers in matches:
            box, problem = _box([float(n) for n in numbers])
            if box is None:
                parsed.problems.append(f"{problem}: {', '.join(numbers)}")
            else:
                parsed.boxes.append(box)
    return parsed


def _box(values: list[float]) -> tuple[tuple[float, float, float, float] | None, str]:
    if any(not -OUT_OF_RANGE_TOLERANCE <= v <= 1 + OUT_OF_RANGE_TOLERANCE for v in values):
        return None, "out of range (coordinates are fractions of the image, 0-1)"
    x0, y0, x1, y1 = (min(1.0, max(0.0, v)) for v in values)
    x0, x1 = sorted((x0, x1))
    y0, y1 = sorted((y0, y1))
    if x1 <= x0 or y1 <= y0:
        return None, "zero area"
    return (x0, y0, x1, y1), ""


def boxes_to_mask(boxes: list[tuple[float, float, float, float]], height: int, width: int) -> np.ndarray:
    """The union of normalised boxes as a binary mask: every pixel a box touches."""
    mask = np.zeros((height, width), bool)
    for x0, y0, x1, y1 in boxes:
        left, top = int(np.floor(x0 * width)), int(np.floor(y0 * height))
        right, bottom = max(left + 1, int(np.ceil(x1 * width))), max(top + 1, int(np.ceil(y1 * height)))
        mask[top:bottom, left:right] = True
    return mask


class VLMError(UserError, RuntimeError):
    """A chat request that failed for good (after retries)."""


class ChatClient:
    """POST {base_url}/chat/completions with one user message: the prompt text and the image
    (a base64 JPEG data URL). Retries connection errors, 429 and 5xx with backoff."""

    def __init__(
        self,
        base_url: str,
        model: str,
        api_key: str | None = None,
        timeout_s: float = 60.0,
        retries: int = 2,
        max_tokens: int = 300,
        temperature: float = 0.0,
    ):
        self.url = base_url.rstrip("/") + "/chat/completions"
        self.model, self.timeout_s, self.retries = model, timeout_s, retries
        self.max_tokens, self.temperature = max_tokens, temperature
        import requests  # here, not at import: loading the registered methods stays fast

        self.session = requests.Session()
        if api_key:
            self.session.headers["Authorization"] = f"Bearer {api_key}"

    def ask(self, prompt: str, image: np.ndarray) -> str:
        """The model's answer to `prompt` about an RGB uint8 image."""
        import cv2
        from requests import RequestException

        ok, jpeg = cv2.imencode(".jpg", np.ascontiguousarray(image[..., ::-1]), [cv2.IMWRITE_JPEG_QUALITY, 90])
        if not ok:
            raise VLMError("could not encode the image as JPEG")
        url = "data:image/jpeg;base64," + base64.b64encode(jpeg.tobytes()).decode("ascii")
        payload = {
            "model": self.model,
            "messages": [
                {
                    "role": "user",
                    "content": [{"type": "text", "text": prompt}, {"type": "image_url", "image_url": {"url": url}}],
                }
            ],
            "max_tokens": self.max_tokens,
            "temperature": self.temperature,
        }
        error = ""
        for attempt in range(self.retries + 1):
            if attempt:
                time.sleep(min(8.0, 0.5 * 2**attempt))
            try:
                response = self.session.post(self.url, json=payload, timeout=self.timeout_s)
            except RequestException as failure:
                error = f"{type(failure).__name__}: {failure}"
                continue
            if response.status_code == 429 or response.status_code >= 500:
                error = f"HTTP {response.status_code}: {response.text[:200]}"
                continue
            if response.status_code != 200:
                raise VLMError(f"{self.url} answered HTTP {response.status_code}: {response.text[:300]}")
            return _content(response)
        raise VLMError(f"{self.url}: no answer after {self.retries + 1} tries ({error})")


def _content(response: requests.Response) -> str:
    try:
        content = response.json()["choices"][0]["message"]["content"]
    except (ValueError, KeyError, IndexError, TypeError):
        raise VLMError(f"not a chat-completions answer: {response.text[:300]}") from None
    if isinstance(content, list):  # content parts
        content = "".join(part.get("text", "") for part in content if isinstance(part, dict))
    return content or ""
