"""Motion from a video (docs/VIDEO.md): decode (PyAV), follow one person, fit the clip
temporally, write IDOL per-frame motion JSON.

    from idol_core.video import extract_motion, save_motion_json
    m = extract_motion("clip.mp4", load_body("free"))      # VideoMotion: full_pose [T,55,3], transl [T,3], betas, camera
    save_motion_json(m, "motion.json")                      # idol animate --motion motion.json
"""
from .decode import VideoError, VideoInfo, probe_video, read_frames, write_video
from .motion import VideoMotion, VideoMotionOptions, extract_motion, joint_positions, motion_to_json, save_motion_json

__all__ = ["VideoError", "VideoInfo", "VideoMotion", "VideoMotionOptions", "extract_motion", "joint_positions",
           "motion_to_json", "probe_video", "read_frames", "save_motion_json", "write_video"]
