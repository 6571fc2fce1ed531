"""Fine-tune a batch of user types in one compiled call (docs/api.md): three believed noise
biases b, LIFT against copy-the-teacher, on the synthetic EMG stand-in at a toy size (about a
minute on 2 CPU cores; drop the size keys for the paper's settings, add data=PATH for real EMG)."""

from liftjax import api

print("pre-training the decoder on the synthetic EMG stand-in...", flush=True)
setup = api.Setup(
    n_sessions=2,
    samples_per_session=200,
    episode_length=50,
    max_steps=40,
    batch_size=64,
    hidden=[64, 64],
    pretrain_epochs=5,
    n_augment=100,
)
users = api.users(noise=[0.0, 0.5, 1.0] * 2)
methods = api.hparams(beta=0.5, lam=0.5, copy_teacher=[0, 0, 0, 1, 1, 1])
print(f"compiling and fine-tuning {len(users['noise'])} user types in one call (about a minute)...", flush=True)
metrics = setup.finetune(users, methods, seeds=0)

for i, b in enumerate(users["noise"]):
    method = "copy-the-teacher" if methods["copy_teacher"][i] else "LIFT"
    print(f"b = {b:.1f}  {method:<16}  intent MAE by session:", " ".join(f"{v:.3f}" for v in metrics["mae"][i]))
