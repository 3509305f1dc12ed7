// Job parameter fields generated from the pipeline's own declarations: GET /api/stages gives
// each stage's parameters as a JSON Schema object (type, default, range or choices, x-unit,
// x-advanced, x-derived), and every field here is built from that, never from a copy.

/** One parameter's JSON Schema, as pipeline.parameters.Parameter.schema writes it. */
export interface ParameterSchema {
  type: string | string[];
  title: string;
  description: string;
  default: unknown;
  minimum?: number;
  exclusiveMinimum?: number;
  maximum?: number;
  enum?: string[];
  "x-unit"?: string;
  "x-advanced": boolean;
  "x-affects-output": boolean;
  "x-derived"?: string;
}

/** A JSON Schema object of parameters (one stage's). */
export interface ParametersSchema {
  properties: Record<string, ParameterSchema>;
}

/** The value a field's text stands for: undefined for empty (the default); an Error naming
 * the parameter when the text is not a value the schema allows. */
export function parameterValue(name: string, schema: ParameterSchema, text: string): unknown {
  const trimmed = text.trim();
  if (trimmed === "") return undefined;
  const kind = Array.isArray(schema.type) ? "geojson" : schema.type;
  if (kind === "boolean") return trimmed === "true";
  if (kind === "string") {
    if (schema.enum && !schema.enum.includes(trimmed)) throw new Error(`${name} must be one of ${schema.enum.join(", ")}`);
    return trimmed;
  }
  if (kind === "geojson") {
    try {
      return JSON.parse(trimmed);
    } catch (error) {
      throw new Error(`${name} is not JSON: ${(error as Error).message}`);
    }
  }
  const value = Number(trimmed);
  const unit = schema["x-unit"] ? ` ${schema["x-unit"]}` : "";
  if (!Number.isFinite(value)) throw new Error(`${name} must be a number`);
  if (kind === "integer" && !Number.isInteger(value)) throw new Error(`${name} must be a whole number`);
  if (schema.minimum !== undefined && value < schema.minimum) throw new Error(`${name} must be at least ${schema.minimum}${unit}`);
  if (schema.exclusiveMinimum !== undefined && value <= schema.exclusiveMinimum) throw new Error(`${name} must be above ${schema.exclusiveMinimum}${unit}`);
  if (schema.maximum !== undefined && value > schema.maximum) throw new Error(`${name} must be at most ${schema.maximum}${unit}`);
  return value;
}

/** What an empty field means, for its placeholder: the default, or how it is derived. */
export function defaultText(schema: ParameterSchema): string {
  if (schema.default === null || schema.default === undefined) return schema["x-derived"] ?? "none";
  return String(schema.default);
}

/** The field's label: name, unit. */
export function labelText(name: string, schema: ParameterSchema): string {
  return schema["x-unit"] ? `${name} (${schema["x-unit"]})` : name;
}
