//! JSON Schemas for the Foxglove message types Orchesis writes (`foxglove.FrameTransforms`,
//! `foxglove.SceneUpdate`, `foxglove.CameraCalibration`), built to mirror the structure, titles, types
//! and constraints of Foxglove's published schemas. The messages themselves are formatted in
//! [`crate::mcap_export`].

use serde_json::{Value, json};

fn time(description: &str) -> Value {
    json!({
        "type": "object", "title": "time",
        "properties": {
            "sec": { "type": "integer", "minimum": 0 },
            "nsec": { "type": "integer", "minimum": 0, "maximum": 999_999_999 }
        },
        "description": description
    })
}

fn duration(description: &str) -> Value {
    json!({
        "type": "object", "title": "duration",
        "properties": {
            "sec": { "type": "integer" },
            "nsec": { "type": "integer", "minimum": 0, "maximum": 999_999_999 }
        },
        "description": description
    })
}

fn xyz(title: &str, description: &str, what: &str) -> Value {
    json!({
        "title": title, "description": description, "type": "object",
        "properties": {
            "x": { "type": "number", "description": format!("x coordinate {what}") },
            "y": { "type": "number", "description": format!("y coordinate {what}") },
            "z": { "type": "number", "description": format!("z coordinate {what}") }
        }
    })
}

fn vector3(description: &str) -> Value {
    xyz("foxglove.Vector3", description, "length")
}

fn point3(description: &str) -> Value {
    xyz("foxglove.Point3", description, "position")
}

fn quaternion(description: &str) -> Value {
    json!({
        "title": "foxglove.Quaternion", "description": description, "type": "object",
        "properties": {
            "x": { "type": "number", "description": "x value" },
            "y": { "type": "number", "description": "y value" },
            "z": { "type": "number", "description": "z value" },
            "w": { "type": "number", "description": "w value" }
        }
    })
}

fn color(description: &str) -> Value {
    json!({
        "title": "foxglove.Color", "description": description, "type": "object",
        "properties": {
            "r": { "type": "number", "description": "Red value between 0 and 1" },
            "g": { "type": "number", "description": "Green value between 0 and 1" },
            "b": { "type": "number", "description": "Blue value between 0 and 1" },
            "a": { "type": "number", "description": "Alpha value between 0 and 1" }
        }
    })
}

fn pose(description: &str) -> Value {
    json!({
        "title": "foxglove.Pose", "description": description, "type": "object",
        "properties": {
            "position": vector3("Point denoting position in 3D space"),
            "orientation": quaternion("Quaternion denoting orientation in 3D space")
        }
    })
}

fn array(items: Value, description: &str) -> Value {
    json!({ "type": "array", "items": items, "description": description })
}

fn primitive(title: &str, description: &str, properties: Value) -> Value {
    json!({ "title": title, "description": description, "type": "object", "properties": properties })
}

fn indices() -> Value {
    array(
        json!({ "type": "integer", "minimum": 0 }),
        "Indices into the `points` and `colors` attribute arrays",
    )
}

/// The JSON Schema of `foxglove.FrameTransforms`.
pub fn frame_transforms_schema() -> Value {
    let transform = primitive(
        "foxglove.FrameTransform",
        "A transform between two reference frames in 3D space",
        json!({
            "timestamp": time("Timestamp of transform"),
            "parent_frame_id": { "type": "string", "description": "Name of the parent frame" },
            "child_frame_id": { "type": "string", "description": "Name of the child frame" },
            "translation": vector3("Translation component of the transform"),
            "rotation": quaternion("Rotation component of the transform")
        }),
    );
    json!({
        "title": "foxglove.FrameTransforms",
        "description": "An array of FrameTransform messages",
        "type": "object",
        "properties": { "transforms": array(transform, "Array of transforms") }
    })
}

/// The JSON Schema of `foxglove.SceneUpdate` (every primitive type of `foxglove.SceneEntity`).
pub fn scene_update_schema() -> Value {
    let deletion = primitive(
        "foxglove.SceneEntityDeletion",
        "Command to remove previously published entities",
        json!({
            "timestamp": time("Timestamp of the deletion. Only matching entities earlier than this timestamp will be deleted."),
            "type": {
                "title": "foxglove.SceneEntityDeletionType",
                "description": "Type of deletion action to perform",
                "oneOf": [
                    { "title": "MATCHING_ID", "const": 0, "description": "Delete the existing entity on the same topic that has the provided `id`" },
                    { "title": "ALL", "const": 1, "description": "Delete all existing entities on the same topic" }
                ]
            },
            "id": { "type": "string", "description": "Identifier which must match if `type` is `MATCHING_ID`." }
        }),
    );
    let kv = primitive(
        "foxglove.KeyValuePair",
        "A key with its associated value",
        json!({ "key": { "type": "string", "description": "Key" }, "value": { "type": "string", "description": "Value" } }),
    );
    let arrow = primitive(
        "foxglove.ArrowPrimitive",
        "A primitive representing an arrow",
        json!({
            "pose": pose("Position of the arrow's tail and orientation of the arrow. Identity orientation means the arrow points in the +x direction."),
            "shaft_length": { "type": "number", "description": "Length of the arrow shaft" },
            "shaft_diameter": { "type": "number", "description": "Diameter of the arrow shaft" },
            "head_length": { "type": "number", "description": "Length of the arrow head" },
            "head_diameter": { "type": "number", "description": "Diameter of the arrow head" },
            "color": color("Color of the arrow")
        }),
    );
    let cube = primitive(
        "foxglove.CubePrimitive",
        "A primitive representing a cube or rectangular prism",
        json!({
            "pose": pose("Position of the center of the cube and orientation of the cube"),
            "size": vector3("Size of the cube along each axis"),
            "color": color("Color of the cube")
        }),
    );
    let sphere = primitive(
        "foxglove.SpherePrimitive",
        "A primitive representing a sphere or ellipsoid",
        json!({
            "pose": pose("Position of the center of the sphere and orientation of the sphere"),
            "size": vector3("Size (diameter) of the sphere along each axis"),
            "color": color("Color of the sphere")
        }),
    );
    let cylinder = primitive(
        "foxglove.CylinderPrimitive",
        "A primitive representing a cylinder, elliptic cylinder, or truncated cone",
        json!({
            "pose": pose("Position of the center of the cylinder and orientation of the cylinder. The flat face(s) are perpendicular to the z-axis."),
            "size": vector3("Size of the cylinder's bounding box"),
            "bottom_scale": { "type": "number", "description": "0-1, ratio of the diameter of the cylinder's bottom face (min z) to the bottom of the bounding box" },
            "top_scale": { "type": "number", "description": "0-1, ratio of the diameter of the cylinder's top face (max z) to the top of the bounding box" },
            "color": color("Color of the cylinder")
        }),
    );
    let line = primitive(
        "foxglove.LinePrimitive",
        "A primitive representing a series of points connected by lines",
        json!({
            "type": {
                "title": "foxglove.LineType",
                "description": "Drawing primitive to use for lines",
                "oneOf": [
                    { "title": "LINE_STRIP", "const": 0, "description": "Connected line segments: 0-1, 1-2, ..., (n-1)-n" },
                    { "title": "LINE_LOOP", "const": 1, "description": "Closed polygon: 0-1, 1-2, ..., (n-1)-n, n-0" },
                    { "title": "LINE_LIST", "const": 2, "description": "Individual line segments: 0-1, 2-3, 4-5, ..." }
                ]
            },
            "pose": pose("Origin of lines relative to reference frame"),
            "thickness": { "type": "number", "description": "Line thickness" },
            "scale_invariant": { "type": "boolean", "description": "Indicates whether `thickness` is a fixed size in screen pixels (true), or specified in world coordinates and scales with distance from the camera (false)" },
            "points": array(point3("A point representing a position in 3D space"), "Points along the line"),
            "color": color("Solid color to use for the whole line. One of `color` or `colors` must be provided."),
            "colors": array(color("A color in RGBA format"), "Per-point colors (if specified, must have the same length as `points`). One of `color` or `colors` must be provided."),
            "indices": indices()
        }),
    );
    let triangles = primitive(
        "foxglove.TriangleListPrimitive",
        "A primitive representing a set of triangles or a surface tiled by triangles",
        json!({
            "pose": pose("Origin of triangles relative to reference frame"),
            "points": array(point3("A point representing a position in 3D space"), "Vertices to use for triangles, interpreted as a list of triples (0-1-2, 3-4-5, ...)"),
            "color": color("Solid color to use for the whole shape. One of `color` or `colors` must be provided."),
            "colors": array(color("A color in RGBA format"), "Per-vertex colors (if specified, must have the same length as `points`). One of `color` or `colors` must be provided."),
            "indices": indices()
        }),
    );
    let text = primitive(
        "foxglove.TextPrimitive",
        "A primitive representing a text label",
        json!({
            "pose": pose("Position of the center of the text box and orientation of the text. Identity orientation means the text is oriented in the xy-plane and flows from -x to +x."),
            "billboard": { "type": "boolean", "description": "Whether the text should respect `pose.orientation` (false) or always face the camera (true)" },
            "font_size": { "type": "number", "description": "Font size (height of one line of text)" },
            "scale_invariant": { "type": "boolean", "description": "Indicates whether `font_size` is a fixed size in screen pixels (true), or specified in world coordinates and scales with distance from the camera (false)" },
            "color": color("Color of the text"),
            "text": { "type": "string", "description": "Text" }
        }),
    );
    let model = primitive(
        "foxglove.ModelPrimitive",
        "A primitive representing a 3D model file loaded from an external URL or embedded data",
        json!({
            "pose": pose("Origin of model relative to reference frame"),
            "scale": vector3("Scale factor to apply to the model along each axis"),
            "color": color("Solid color to use for the whole model if `override_color` is true."),
            "override_color": { "type": "boolean", "description": "Whether to use the color specified in `color` instead of any materials embedded in the original model." },
            "url": { "type": "string", "description": "URL pointing to model file. One of `url` or `data` should be provided." },
            "media_type": { "type": "string", "description": "[Media type](https://developer.mozilla.org/en-US/docs/Web/HTTP/Basics_of_HTTP/MIME_types) of embedded model (e.g. `model/gltf-binary`). Required if `data` is provided instead of `url`. Overrides the inferred media type if `url` is provided." },
            "data": { "type": "string", "contentEncoding": "base64", "description": "Embedded model. One of `url` or `data` should be provided. If `data` is provided, `media_type` must be set to indicate the type of the data." }
        }),
    );
    let entity = primitive(
        "foxglove.SceneEntity",
        "A visual element in a 3D scene. An entity may be composed of multiple primitives which all share the same frame of reference.",
        json!({
            "timestamp": time("Timestamp of the entity"),
            "frame_id": { "type": "string", "description": "Frame of reference" },
            "id": { "type": "string", "description": "Identifier for the entity. A entity will replace any prior entity on the same topic with the same `id`." },
            "lifetime": duration("Length of time (relative to `timestamp`) after which the entity should be automatically removed. Zero value indicates the entity should remain visible until it is replaced or deleted."),
            "frame_locked": { "type": "boolean", "description": "Whether the entity should keep its location in the fixed frame (false) or follow the frame specified in `frame_id` as it moves relative to the fixed frame (true)" },
            "metadata": array(kv, "Additional user-provided metadata associated with the entity. Keys must be unique."),
            "arrows": array(arrow, "Arrow primitives"),
            "cubes": array(cube, "Cube primitives"),
            "spheres": array(sphere, "Sphere primitives"),
            "cylinders": array(cylinder, "Cylinder primitives"),
            "lines": array(line, "Line primitives"),
            "triangles": array(triangles, "Triangle list primitives"),
            "texts": array(text, "Text primitives"),
            "models": array(model, "Model primitives")
        }),
    );
    json!({
        "title": "foxglove.SceneUpdate",
        "description": "An update to the entities displayed in a 3D scene",
        "type": "object",
        "properties": {
            "deletions": array(deletion, "Scene entities to delete"),
            "entities": array(entity, "Scene entities to add or replace")
        }
    })
}

/// The JSON Schema of `foxglove.CameraCalibration`.
pub fn camera_calibration_schema() -> Value {
    let nums = |n: usize, d: &str| json!({ "type": "array", "items": { "type": "number" }, "minItems": n, "maxItems": n, "description": d });
    json!({
        "title": "foxglove.CameraCalibration",
        "description": "Camera calibration parameters",
        "type": "object",
        "properties": {
            "timestamp": time("Timestamp of calibration data"),
            "frame_id": { "type": "string", "description": "Frame of reference for the camera. The origin of the frame is the optical center of the camera. +x points to the right in the image, +y points down, and +z points into the plane of the image." },
            "width": { "type": "integer", "minimum": 0, "description": "Image width" },
            "height": { "type": "integer", "minimum": 0, "description": "Image height" },
            "distortion_model": { "type": "string", "description": "Name of distortion model" },
            "D": { "type": "array", "items": { "type": "number" }, "description": "Distortion parameters" },
            "K": nums(9, "Intrinsic camera matrix (3x3 row-major matrix)"),
            "R": nums(9, "Rectification matrix (stereo cameras only, 3x3 row-major matrix)"),
            "P": nums(12, "Projection/camera matrix (3x4 row-major matrix)")
        }
    })
}

/// The JSON Schema of `foxglove.CompressedImage` (bytes are base64 in the JSON encoding).
pub fn compressed_image_schema() -> Value {
    json!({
        "title": "foxglove.CompressedImage",
        "description": "A compressed image",
        "type": "object",
        "properties": {
            "timestamp": time("Timestamp of image"),
            "frame_id": { "type": "string", "description": "Frame of reference for the image. The origin of the frame is the optical center of the camera. +x points to the right in the image, +y points down, and +z points into the plane of the image." },
            "data": { "type": "string", "contentEncoding": "base64", "description": "Compressed image data" },
            "format": { "type": "string", "description": "Image format\n\nSupported values: `jpeg`, `png`, `webp`, `avif`" }
        }
    })
}
