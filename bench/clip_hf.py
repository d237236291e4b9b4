#!/usr/bin/env python3
"""Compare guidec's candle CLIP with Hugging Face transformers on the same
HF-layout weights, the same patches and the same phrases.

    pip install torch transformers pillow numpy   # CPU torch is large
    cargo build --release
    python3 bench/clip_hf.py [--model models/clip-lake] [--image maps/lake/overhead.png]

It runs `guidec clip embed` (candle: patch and phrase embeddings, patches/s),
loads the folder with `transformers.CLIPModel`, feeds it the same 32 px
windows (every 8 px; CLIP mean/std normalisation, resized to the model's
input size with bilinear filtering when that differs from 32) and the same
token ids, and prints the maximum absolute difference of the unit
embeddings (target < 1e-4) and the throughput ratio candle / transformers
(target >= 1), both on this machine.
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

MEAN = [0.48145466, 0.4578275, 0.40821073]
STD = [0.26862954, 0.26130258, 0.2757771]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--model", default="models/clip-lake")
    ap.add_argument("--image", default="maps/lake/overhead.png")
    ap.add_argument("--guidec", default="target/release/guidec")
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()

    try:
        import numpy as np
        import torch
        from PIL import Image
        from transformers import CLIPModel
    except ImportError as e:
        sys.exit(f"needs torch, transformers, pillow and numpy ({e}); see the docstring")

    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "candle.json")
        subprocess.run(
            [args.guidec, "clip", "embed", "--model", args.model, "--image", args.image,
             "--out", out, "--repeat", str(args.repeat)],
            check=True,
        )
        with open(out) as f:
            ref = json.load(f)

    torch.set_num_threads(os.cpu_count() or 1)
    model = CLIPModel.from_pretrained(args.model).eval()
    size = model.config.vision_config.image_size
    img = np.asarray(Image.open(args.image).convert("RGB"))
    w, s = ref["window_px"], ref["stride_px"]
    crops = []
    for y in range(0, img.shape[0] - w + 1, s):
        for x in range(0, img.shape[1] - w + 1, s):
            c = img[y:y + w, x:x + w]
            if size != w:
                c = np.asarray(Image.fromarray(c).resize((size, size), Image.BILINEAR))
            crops.append(c)
    px = np.stack(crops).astype(np.float32) / 255.0
    px = (px - np.array(MEAN, dtype=np.float32)) / np.array(STD, dtype=np.float32)
    px = torch.from_numpy(px).permute(0, 3, 1, 2).contiguous()
    ids = torch.tensor(ref["phrase_ids"], dtype=torch.long)

    def feats(o):
        # transformers < 5 returns the projected features, >= 5 an output
        # object whose pooler_output holds them
        return o if torch.is_tensor(o) else o.pooler_output

    with torch.no_grad():
        img_emb = torch.nn.functional.normalize(feats(model.get_image_features(pixel_values=px)), dim=-1)
        txt_emb = torch.nn.functional.normalize(feats(model.get_text_features(input_ids=ids)), dim=-1)
        t = time.perf_counter()
        for _ in range(args.repeat):
            for k in range(0, px.shape[0], 256):
                model.get_image_features(pixel_values=px[k:k + 256])
        hf_per_s = px.shape[0] * args.repeat / (time.perf_counter() - t)

    d_img = np.abs(img_emb.numpy() - np.array(ref["patch_embeddings"], dtype=np.float32)).max()
    d_txt = np.abs(txt_emb.numpy() - np.array(ref["phrase_embeddings"], dtype=np.float32)).max()
    print(json.dumps({
        "patches": int(px.shape[0]),
        "max_abs_diff_image": float(d_img),
        "max_abs_diff_text": float(d_txt),
        "candle_patches_per_s": ref["patches_per_s"],
        "transformers_patches_per_s": hf_per_s,
        "ratio_candle_over_transformers": ref["patches_per_s"] / hf_per_s,
        "torch": torch.__version__,
        "threads": torch.get_num_threads(),
    }, indent=2))
    ok = max(d_img, d_txt) < 1e-4
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()
