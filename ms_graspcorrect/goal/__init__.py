"""Stage 2, visual goal generation: inpainted background, the object moved under the chosen
contacts, and the blended goal image (see :mod:`.compose`)."""

from .compose import GoalComposer, GoalConfig, GoalImage, fit_similarity, goal_tcp_pose
from .inpaint import INPAINTERS, LaMaInpainter, OpenCVInpainter, make_inpainter
from .metrics import image_psnr, image_ssim, mask_iou

__all__ = ["INPAINTERS", "GoalComposer", "GoalConfig", "GoalImage", "LaMaInpainter", "OpenCVInpainter",
           "fit_similarity", "goal_tcp_pose", "image_psnr", "image_ssim", "make_inpainter", "mask_iou"]
